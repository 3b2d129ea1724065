"""Compile-cost benchmark (float64, CPU): prints one JSON object.

For the one-rod pendulum `simulate` (RK4, 1 s at dt = 1e-3), the forward-mode Jacobian of its
final state with respect to mass and inertia (RK4 with its stages written out and with
`stage_loop=True`, as the swing fits run it) and the four-bar `kinematics` (one crank revolution
at dt = 1e-3, alone and vmapped over 4 designs): XLA compile time of the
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
    def final_state_jacobian(solver):
        def final_state(mass_inertia):
            model = pendulum.replace(mass=mass_inertia[:1], inertia=mass_inertia[1:])
            return jaxmbd.simulate(model, 1.0, 1e-3, solver=solver, throw=False).q[-1]

        return jax.jacfwd(final_state)

    mass_inertia = jnp.concatenate([pendulum.mass, pendulum.inertia])
    cases = {
        "pendulum_simulate": (lambda m: jaxmbd.simulate(m, 1.0, 1e-3, throw=False), pendulum),
        "pendulum_jacfwd": (final_state_jacobian(jaxmbd.RK4()), mass_inertia),
        "pendulum_jacfwd_stage_loop": (final_state_jacobian(jaxmbd.RK4(stage_loop=True)), mass_inertia),
        "four_bar_kinematics": (kinematics, four_bar),
        "four_bar_kinematics_vmap4": (jax.vmap(kinematics), designs),
    }
    report = {name: compile_cost(fn, model) for name, (fn, model) in cases.items()}
    print(json.dumps({"machine": machine_info(), **report}))


if __name__ == "__main__":
    main()
