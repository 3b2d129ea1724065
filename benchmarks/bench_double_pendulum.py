"""Double-pendulum benchmark (RK4, dt = 1e-3, float64, CPU): prints one JSON object.

Measures, in one run: compile time, steps/s of one trajectory, trajectory-steps/s of vmapped
batches, a 256-mass sweep of 1000 steps each, reverse-mode gradient time over forward time, and
the in-run NumPy baseline (`numpy_baseline.py`, a straightforward port of the same formulation).
Programs are compiled with `jaxmbd.jit` (jax.jit with `jaxmbd.compiler_options()`).
Run: `python benchmarks/bench_double_pendulum.py [--quick] [--devices N]`. With `--devices N` the
host CPU is split into N XLA devices and the batched runs are sharded over them (jax.sharding).
"""

import argparse
import json
import os
import sys
import time


def _arguments():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="fewer repeats and smaller batches")
    parser.add_argument("--unroll", type=int, default=1, help="steps unrolled per loop iteration")
    parser.add_argument("--devices", type=int, default=1, help="XLA host devices to shard batches over")
    return parser.parse_args()


ARGS = _arguments()
if ARGS.devices > 1:  # must be set before JAX starts
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count={ARGS.devices}"

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from jax.sharding import Mesh, NamedSharding, PartitionSpec  # noqa: E402

import jaxmbd  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from numpy_baseline import simulate_numpy  # noqa: E402
from timing import best_time, machine_info  # noqa: E402

DT = 1e-3
SOLVER = jaxmbd.RK4(unroll=ARGS.unroll)


def with_mass(model, m1):
    return eqx.tree_at(lambda m: m.mass, model, model.mass.at[0].set(m1))


def batch_of(values):
    """Place a batch on the devices, split along its first axis when there are several."""
    if len(jax.devices()) == 1 or values.shape[0] % len(jax.devices()):
        return values
    mesh = Mesh(jax.devices(), ("batch",))
    return jax.device_put(values, NamedSharding(mesh, PartitionSpec("batch")))


def main():
    args = ARGS
    repeats = 2 if args.quick else 5
    model = jaxmbd.models.double_pendulum()
    t1 = 3.0
    nsteps = int(round(t1 / DT))
    out = {
        "machine": machine_info(),
        "problem": {"model": "double-pendulum", "integrator": "rk4", "dt": DT, "t1": t1, "dtype": "float64"},
    }

    def trajectory(model):
        return jaxmbd.simulate(model, t1, DT, solver=SOLVER).q

    # One trajectory: the first call includes compilation. `trajectory` keeps q only; the full
    # Solution also evaluates accelerations, multipliers and reactions at every saved step.
    compile_s, run_s = best_time(jaxmbd.jit(trajectory), model, repeats=repeats)
    out["single"] = {"compile_s": compile_s, "run_s": run_s, "steps_per_s": nsteps / run_s}
    full_c, full_r = best_time(lambda m: jaxmbd.simulate(m, t1, DT, solver=SOLVER), model, repeats=repeats)
    out["single_full_solution"] = {"compile_s": full_c, "run_s": full_r, "steps_per_s": nsteps / full_r}

    # Vmapped batches over the first mass.
    batches = (1, 64, 256) if args.quick else (1, 64, 1024)
    out["batched"] = []
    for batch in batches:
        masses = batch_of(jnp.linspace(0.5, 1.5, batch))
        fn = jaxmbd.jit(jax.vmap(lambda m1: trajectory(with_mass(model, m1))))
        c, r = best_time(fn, masses, repeats=max(1, repeats // 2))
        out["batched"].append({"batch": batch, "compile_s": c, "run_s": r, "trajectory_steps_per_s": batch * nsteps / r})

    # 256-mass sweep, 1000 steps each.
    masses = batch_of(jnp.linspace(0.5, 1.5, 256))
    sweep = jaxmbd.jit(jax.vmap(lambda m1: jaxmbd.simulate(with_mass(model, m1), 1.0, DT, solver=SOLVER).q))
    c, r = best_time(sweep, masses, repeats=repeats)
    out["sweep_256_masses_1000_steps"] = {"compile_s": c, "run_s": r, "trajectory_steps_per_s": 256 * 1000 / r}

    # Reverse-mode gradient of a trajectory loss with respect to the masses, over forward time.
    def loss(mass):
        q = jaxmbd.simulate(eqx.tree_at(lambda m: m.mass, model, mass), t1, DT, solver=SOLVER).q
        return jnp.sum(q[:, :, 2] ** 2)

    fwd_c, fwd_r = best_time(jaxmbd.jit(loss), model.mass, repeats=repeats)
    grad_c, grad_r = best_time(jaxmbd.jit(jax.grad(loss)), model.mass, repeats=repeats)
    out["gradient"] = {
        "forward_run_s": fwd_r,
        "grad_run_s": grad_r,
        "grad_over_forward": grad_r / fwd_r,
        "grad_compile_s": grad_c,
    }

    # NumPy baseline, same formulation, in the same run.
    n_np = 500 if args.quick else 3000
    start = time.perf_counter()
    simulate_numpy(n_np, DT)
    np_s = time.perf_counter() - start
    out["numpy_baseline"] = {"steps": n_np, "run_s": np_s, "steps_per_s": n_np / np_s}
    out["ratios"] = {
        "single_over_numpy": out["single"]["steps_per_s"] / out["numpy_baseline"]["steps_per_s"],
        "sweep_over_numpy": out["sweep_256_masses_1000_steps"]["trajectory_steps_per_s"] / out["numpy_baseline"]["steps_per_s"],
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
