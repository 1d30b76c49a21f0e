"""Timing shared by the PyTorch peers of the benches: a few warm-up calls of `step`, then the median
and mean wall time of `steps` calls, printed on one line with the thread and parameter counts."""

import statistics
import time

import torch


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
