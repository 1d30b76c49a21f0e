"""Shared by the PyTorch peers of the benches: the command line (`--steps`, `--threads`), and the
timing — a few warm-up calls of `step`, then the median and mean wall time of `steps` calls, printed
on one line with the thread and parameter counts."""

import argparse
import statistics
import time

import torch


def setup() -> argparse.Namespace:
    """Parses `--steps` (default 30) and `--threads` (default 2), sets the thread count and seed 0."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--steps", type=int, default=30)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    return args


def report(step, net: torch.nn.Module, steps: int, warmup: int = 5) -> None:
    for _ in range(warmup):
        step()
    times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        step()
        times.append((time.perf_counter() - t0) * 1e3)
    params = sum(p.numel() for p in net.parameters())
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} threads, {params} parameters: "
        f"median {statistics.median(times):.1f} ms, mean {statistics.mean(times):.1f} ms over {steps} steps"
    )
