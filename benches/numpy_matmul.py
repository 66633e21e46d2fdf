"""NumPy reference for benches/cpu_matmul.rs: median GFLOP/s of a @ b (float32).

Usage: python3 benches/numpy_matmul.py THREADS M K N [M K N ...]
Prints one line per shape: "M K N GFLOPS".
"""
import os
import sys

threads = sys.argv[1]
for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = threads

import time  # noqa: E402

import numpy as np  # noqa: E402

dims = list(map(int, sys.argv[2:]))
for i in range(0, len(dims), 3):
    m, k, n = dims[i : i + 3]
    rng = np.random.default_rng(0)
    a = rng.standard_normal((m, k), dtype=np.float32)
    b = rng.standard_normal((k, n), dtype=np.float32)
    a @ b  # warm up
    flops = 2.0 * m * n * k
    reps = max(3, min(50, int(2e10 / flops)))
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        a @ b
        times.append(time.perf_counter() - t)
    times.sort()
    print(m, k, n, flops / times[len(times) // 2] / 1e9, flush=True)
