"""PyTorch CPU peer of benches/denoiser_step.rs: the same denoiser (width 256, 4 pre-norm blocks of
4 heads, 1,024-wide ELU MLP; a step token from the sinusoidal embedding of k, T_o = 2 observation
tokens of 300 values, T_p = 4 action tokens of 24, learned positions; condition tokens attend to
each other, action token j to the conditions and to actions <= j), batch 256, K = 10. One step =
noise draws, forward, MSE to the noise, backward, clip_grad_norm_(1.0), AdamW(lr 1e-4, wd 1e-3).

    python3 benches/denoiser_step_torch.py [--threads 2] [--steps 30]

Prints the median and mean step time in milliseconds.
"""

import math
import torch
from torch import nn

from torch_timing import report, setup

D, LAYERS, HEADS, TO, TP, OBS, ACT, BATCH, K = 256, 4, 4, 2, 4, 300, 24, 256, 10


class Block(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.ln1 = nn.LayerNorm(D)
        self.attn = nn.MultiheadAttention(D, HEADS, batch_first=True)
        self.ln2 = nn.LayerNorm(D)
        self.mlp = nn.Sequential(nn.Linear(D, 4 * D), nn.ELU(), nn.Linear(4 * D, D))

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        h = self.ln1(x)
        x = x + self.attn(h, h, h, attn_mask=mask, need_weights=False)[0]
        return x + self.mlp(self.ln2(x))


class Denoiser(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.step_in = nn.Linear(D, D)
        self.obs_in = nn.Linear(OBS, D)
        self.act_in = nn.Linear(ACT, D)
        self.pos = nn.Parameter(0.02 * torch.randn(1 + TO + TP, D))
        self.blocks = nn.ModuleList([Block() for _ in range(LAYERS)])
        self.ln = nn.LayerNorm(D)
        self.head = nn.Linear(D, ACT)
        cond, t = 1 + TO, 1 + TO + TP
        allowed = torch.zeros(t, t, dtype=torch.bool)
        for i in range(t):
            for j in range(t):
                allowed[i, j] = (j < cond) if i < cond else (j <= i)
        self.register_buffer("mask", ~allowed)

    def forward(self, noisy: torch.Tensor, obs: torch.Tensor, emb: torch.Tensor) -> torch.Tensor:
        b = noisy.shape[0]
        tokens = torch.cat(
            [
                self.step_in(emb).unsqueeze(1),
                self.obs_in(obs.view(b, TO, OBS)),
                self.act_in(noisy.view(b, TP, ACT)),
            ],
            dim=1,
        ) + self.pos
        for blk in self.blocks:
            tokens = blk(tokens, self.mask)
        return self.head(self.ln(tokens[:, 1 + TO :])).reshape(b, TP * ACT)


def step_embedding(k: torch.Tensor) -> torch.Tensor:
    h = D // 2
    w = torch.exp(-math.log(10000.0) * torch.arange(h) / h)
    a = k.float().unsqueeze(1) * w
    return torch.cat([torch.sin(a), torch.cos(a)], dim=1)


def main() -> None:
    args = setup()
    net = Denoiser()
    opt = torch.optim.AdamW(net.parameters(), lr=1e-4, betas=(0.9, 0.999), eps=1e-8, weight_decay=1e-3)
    alpha_bar = torch.cos((torch.arange(K) + 1) / K * math.pi / 2) ** 2 + 1e-4
    actions = torch.rand(BATCH, TP * ACT) * 2 - 1
    obs = torch.rand(BATCH, TO * OBS) * 2 - 1

    def step() -> None:
        k = torch.randint(0, K, (BATCH,))
        eps = torch.randn(BATCH, TP * ACT)
        ab = alpha_bar[k].unsqueeze(1)
        noisy = ab.sqrt() * actions + (1 - ab).sqrt() * eps
        loss = torch.nn.functional.mse_loss(net(noisy, obs, step_embedding(k)), eps)
        opt.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(net.parameters(), 1.0)
        opt.step()

    report(step, net, args.steps)


if __name__ == "__main__":
    main()
