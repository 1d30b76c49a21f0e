"""scikit-learn peer of `cargo bench -p unidex-trainer --bench kmeans`: the same 270,000 x 64 features
(written by the bench with KMEANS_BENCH_DUMP=<file>) into 20 clusters, k-means++ (scikit-learn's greedy
variant), one init, Lloyd, tol=0 so it stops, like ours, when no assignment changes (or at 300 passes).

    python3 trainer/benches/kmeans_sklearn.py <file> [--threads 2] [--runs 5]
"""
import argparse
import time

import numpy as np
from sklearn.cluster import KMeans
from threadpoolctl import threadpool_limits

ap = argparse.ArgumentParser()
ap.add_argument("features")
ap.add_argument("--threads", type=int, default=2)
ap.add_argument("--runs", type=int, default=5)
args = ap.parse_args()
z = np.fromfile(args.features, dtype="<f4").reshape(-1, 64)
times = []
with threadpool_limits(limits=args.threads):
    for run in range(args.runs):
        km = KMeans(n_clusters=20, init="k-means++", n_init=1, max_iter=300, tol=0.0,
                    algorithm="lloyd", random_state=run)
        t = time.perf_counter()
        km.fit(z)
        times.append(time.perf_counter() - t)
        print(f"run {run}: {times[-1]:.3f} s, {km.n_iter_} iterations, inertia {km.inertia_:.6e}")
print(f"{args.threads} thread(s): median {np.median(times):.3f} s over {args.runs} runs")
