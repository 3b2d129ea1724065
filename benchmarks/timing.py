"""Timing helper shared by the benchmark scripts."""

import time

import jax


def best_time(fn, *args, repeats):
    """Compile time (first call) and best wall time of `repeats` further calls (s)."""
    start = time.perf_counter()
    jax.block_until_ready(fn(*args))
    compile_s = time.perf_counter() - start
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - start)
    return compile_s, min(times)
