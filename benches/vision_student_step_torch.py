"""PyTorch CPU peer of benches/vision_student_step.rs: the vision student at the paper's backbone
sizes — PointNets [64, 128, 256] (ELU after every layer, max over points) over 128 hand, 128 object
and 256 scene points of 4 channels; a robot-state MLP 191 -> 256 -> 256; two pre-norm Transformer
blocks (4 heads, 512-wide ELU MLP) over the four tokens; attention pooling (a learned query, keys
without bias, 4 heads); a head 256 -> 128 -> 64; the policy MLP [64 + 191] -> 256, 256, 128 -> 24.
Batch 500; one step = forward, MSE to the labels, backward, clip_grad_norm_(1.0), Adam(lr 3e-4).

    python3 benches/vision_student_step_torch.py [--threads 2] [--steps 30]

Prints the median and mean step time in milliseconds.
"""

import torch
from torch import nn

from torch_timing import report, setup

B, ROBOT, ACT, DIM, HEADS = 500, 191, 24, 256, 4
POINTS = (128, 128, 256)


def mlp(widths: list[int], last_act: bool) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(widths, widths[1:])):
        layers.append(nn.Linear(a, b))
        if last_act or i + 2 < len(widths):
            layers.append(nn.ELU())
    return nn.Sequential(*layers)


class Block(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.ln1 = nn.LayerNorm(DIM)
        self.attn = nn.MultiheadAttention(DIM, HEADS, batch_first=True)
        self.ln2 = nn.LayerNorm(DIM)
        self.mlp = mlp([DIM, 512, DIM], last_act=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.ln1(x)
        x = x + self.attn(h, h, h, need_weights=False)[0]
        return x + self.mlp(self.ln2(x))


class Pool(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.q = nn.Parameter(torch.randn(1, DIM) * 0.1)
        self.k = nn.Linear(DIM, DIM, bias=False)
        self.v = nn.Linear(DIM, DIM)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, t, _ = x.shape
        dh = DIM // HEADS
        k = self.k(x).view(b, t, HEADS, dh)
        v = self.v(x).view(b, t, HEADS, dh)
        q = self.q.view(1, 1, HEADS, dh)
        a = torch.softmax((k * q).sum(-1) / dh**0.5, dim=1)  # [b, t, heads]
        return (a.unsqueeze(-1) * v).sum(1).reshape(b, DIM)


class Student(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.pn = nn.ModuleList([mlp([4, 64, 128, 256], last_act=True) for _ in POINTS])
        self.state = mlp([ROBOT, 256, DIM], last_act=False)
        self.blocks = nn.ModuleList([Block(), Block()])
        self.pool = Pool()
        self.head = mlp([DIM, 128, 64], last_act=False)
        self.policy = mlp([64 + ROBOT, 256, 256, 128, ACT], last_act=False)

    def forward(self, robot: torch.Tensor, sets: list[torch.Tensor]) -> torch.Tensor:
        tokens = [pn(s).max(dim=1).values for pn, s in zip(self.pn, sets)]
        tokens.append(self.state(robot))
        x = torch.stack(tokens, dim=1)
        for blk in self.blocks:
            x = blk(x)
        f = self.head(self.pool(x))
        return self.policy(torch.cat([f, robot], dim=1))


def main() -> None:
    args = setup()
    net = Student()
    opt = torch.optim.Adam(net.parameters(), lr=3e-4, betas=(0.9, 0.999), eps=1e-8)
    robot = torch.rand(B, ROBOT) * 2 - 1
    sets = [torch.rand(B, n, 4) * 2 - 1 for n in POINTS]
    labels = torch.rand(B, ACT) * 2 - 1

    def step() -> None:
        loss = torch.nn.functional.mse_loss(net(robot, sets), labels)
        opt.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(net.parameters(), 1.0)
        opt.step()

    report(step, net, args.steps)


if __name__ == "__main__":
    main()
