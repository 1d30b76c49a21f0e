"""PyTorch CPU peer of benches/ppo_update.rs: one PPO minibatch step of the Table 5 actor-critic
(273 -> 1024, 1024, 512, 512 -> 24 actor, -> 1 critic, ELU, learned log-std) at minibatch 2,048:
forward of both networks, KL, clipped surrogate + clipped value loss, backward, clip_grad_norm_(1.0),
Adam(lr 3e-4).

    python3 benches/ppo_update_torch.py [--threads 2] [--steps 20]

Prints the median and mean step time in milliseconds.
"""

import argparse
import math
import statistics
import time

import torch
from torch import nn


def mlp(widths: list[int], out: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for a, b in zip(widths, widths[1:]):
        layers += [nn.Linear(a, b), nn.ELU()]
    layers.append(nn.Linear(widths[-1], out))
    return nn.Sequential(*layers)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    n, obs, act, clip = 2048, 273, 24, 0.2
    widths = [obs, 1024, 1024, 512, 512]
    actor, critic = mlp(widths, act), mlp(widths, 1)
    log_std = nn.Parameter(torch.full((act,), math.log(0.8)))
    params = list(actor.parameters()) + list(critic.parameters()) + [log_std]
    opt = torch.optim.Adam(params, lr=3e-4, betas=(0.9, 0.999), eps=1e-8)
    x = torch.randn(n, obs)
    a = torch.randn(n, act)
    mu_old = 0.1 * torch.randn(n, act)
    ls_old = torch.full((act,), math.log(0.8))
    lp_old = torch.distributions.Normal(mu_old, ls_old.exp()).log_prob(a).sum(-1)
    v_old, ret, adv = torch.randn(n), torch.randn(n), torch.randn(n)

    def step() -> None:
        mu = actor(x)
        v = critic(x).squeeze(-1)
        dist = torch.distributions.Normal(mu, log_std.exp())
        with torch.no_grad():
            sn = log_std.exp()
            so = ls_old.exp()
            kl = (log_std - ls_old + (so**2 + (mu_old - mu) ** 2) / (2 * sn**2) - 0.5).sum(-1).mean()
        ratio = torch.exp(dist.log_prob(a).sum(-1) - lp_old)
        surr = torch.max(-adv * ratio, -adv * torch.clamp(ratio, 1 - clip, 1 + clip)).mean()
        vc = v_old + (v - v_old).clamp(-clip, clip)
        vloss = torch.max((v - ret) ** 2, (vc - ret) ** 2).mean()
        loss = surr + 1.0 * vloss
        opt.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(params, 1.0)
        opt.step()
        del kl

    for _ in range(3):
        step()
    times = []
    for _ in range(args.steps):
        t0 = time.perf_counter()
        step()
        times.append((time.perf_counter() - t0) * 1e3)
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} threads: "
        f"median {statistics.median(times):.1f} ms, mean {statistics.mean(times):.1f} ms over {args.steps} steps"
    )


if __name__ == "__main__":
    main()
