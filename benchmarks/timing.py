"""Timing and machine description shared by the benchmark scripts."""

import os
import platform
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


def machine_info():
    """The machine a benchmark ran on: platform, processor, CPU count, JAX devices and version."""
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "devices": [str(d) for d in jax.devices()],
        "jax": jax.__version__,
    }
