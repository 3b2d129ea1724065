"""Compile-cost benchmark (float64, CPU): prints one JSON object.

For the one-rod pendulum `simulate` (RK4, 1 s at dt = 1e-3) and the four-bar `kinematics` (one
crank revolution at dt = 1e-3, alone and vmapped over 4 designs): XLA compile time of the
lowered program as CPU seconds of this process (`time.process_time`, less sensitive than wall
time to other work on a shared machine; XLA compiles on one thread) and wall seconds, and the
number of fusions (kernels) in the optimised program, which compile time follows. Tracing and
lowering are not counted. Compare two source trees by running this script in each, back to back.
JAX keeps a compiled program in memory, so each program is compiled once per run: repeat the
run to see the spread. Run: `python benchmarks/bench_compile.py`.
"""

import json
import os
import re
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp

import jaxmbd

sys.path.insert(0, os.path.dirname(__file__))
from timing import machine_info


def compile_cost(fn, *args):
    """CPU and wall seconds of compiling `fn` lowered at `args`, and its fusion count."""
    lowered = jaxmbd.jit(fn).lower(*args)
    start_cpu, start_wall = time.process_time(), time.perf_counter()
    compiled = lowered.compile()
    cpu, wall = time.process_time() - start_cpu, time.perf_counter() - start_wall
    fusions = len(re.findall(r"^\s*\S+ = \S+ fusion\(", compiled.as_text(), re.M))
    return {"compile_cpu_s": round(cpu, 3), "compile_wall_s": round(wall, 3), "fusions": fusions}


def main():
    pendulum, four_bar = jaxmbd.models.pendulum(), jaxmbd.models.four_bar()
    designs = jax.tree.map(lambda x: jnp.stack([x] * 4) if isinstance(x, jax.Array) else x, four_bar)
    kinematics = lambda m: jaxmbd.kinematics(m, 1.0, 1e-3, throw=False)
    cases = {
        "pendulum_simulate": (lambda m: jaxmbd.simulate(m, 1.0, 1e-3, throw=False), pendulum),
        "four_bar_kinematics": (kinematics, four_bar),
        "four_bar_kinematics_vmap4": (jax.vmap(kinematics), designs),
    }
    report = {name: compile_cost(fn, model) for name, (fn, model) in cases.items()}
    print(json.dumps({"machine": machine_info(), **report}))


if __name__ == "__main__":
    main()
