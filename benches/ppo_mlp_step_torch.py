"""PyTorch CPU peer of benches/ppo_mlp_step.rs: the same MLP (300 -> 1024, 1024, 512, 512 -> 24, ELU),
batch 2,048, 2 threads; one step = forward, MSE loss, backward, clip_grad_norm_(1.0), Adam(lr 3e-4).

    python3 benches/ppo_mlp_step_torch.py [--steps 30]

Prints the median and mean step time in milliseconds.
"""

import torch
from torch import nn

from torch_timing import report, setup


def main() -> None:
    args = setup()

    widths = [300, 1024, 1024, 512, 512]
    layers: list[nn.Module] = []
    for a, b in zip(widths, widths[1:]):
        layers += [nn.Linear(a, b), nn.ELU()]
    layers.append(nn.Linear(widths[-1], 24))
    net = nn.Sequential(*layers)
    opt = torch.optim.Adam(net.parameters(), lr=3e-4, betas=(0.9, 0.999), eps=1e-8)
    x = torch.rand(2048, 300) * 2 - 1
    target = torch.rand(2048, 24) * 2 - 1

    def step() -> None:
        loss = torch.nn.functional.mse_loss(net(x), target)
        opt.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(net.parameters(), 1.0)
        opt.step()

    report(step, net, args.steps)


if __name__ == "__main__":
    main()
