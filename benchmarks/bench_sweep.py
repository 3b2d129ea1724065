"""Design-sweep benchmark (float64, CPU): prints one JSON object.

Four-bar kinematic sweep: the zoo four-bar with its rocker's ground pivot moved within +-3 cm
(x and y), one crank revolution at dt = 1e-3 s (1001 samples), positions by Newton-Raphson,
velocities, accelerations and the motor torque by inverse dynamics at every sample:
`jaxmbd.jit(jax.vmap(...))` of `jaxmbd.kinematics` (jax.jit with `jaxmbd.compiler_options()`;
plain `jax.jit` reported beside it) against the vectorised NumPy baseline
(`numpy_four_bar.py`, `np.linalg.solve` on stacked (B, 9, 9) arrays) at the same batch sizes,
run back to back, their torques checked against each other.

Designs per second of the sweep evaluator (`jaxmbd.fitting.sweep.evaluator`: jit once, vmap over
a batch) against batch size, for the seed 000 slider knee (kinematics + inverse dynamics over
one 6 s flexion cycle of the eq. 2 drive at the example's sampling, dt = 0.05 s, with the
sweep's metrics: reactions, work and power, knee range, singularity margin) and for the double
pendulum (forward dynamics, RK4),
against a Python loop of single jitted runs of the same evaluator (batch 1) and, for the double
pendulum, the NumPy baseline (`numpy_baseline.py`; no NumPy port of the knee exists). Scaling
over 1, 2, 4 forced CPU devices runs this script in subprocesses with
XLA_FLAGS=--xla_force_host_platform_device_count=N (the batch sharded as in `sweep`). Compile
time (first call) is reported apart from the best of the timed repeats.
Run: `python benchmarks/bench_sweep.py [--quick]`.
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import time


def _arguments():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="coarser time step, smaller batches, fewer repeats")
    parser.add_argument("--child", choices=["knee", "pendulum"], help="(internal) one device-scaling run")
    parser.add_argument("--batch", type=int, default=256, help="(internal) batch of the device-scaling run")
    return parser.parse_args()


ARGS = _arguments()

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec
from jaxmbd.fitting.sweep import Analysis, Design, Metrics, Variable, evaluator
from tqdm import tqdm

import jaxmbd

sys.path.insert(0, os.path.dirname(__file__))
from numpy_baseline import simulate_numpy
from numpy_four_bar import four_bar_torques
from timing import best_time

REPEATS = 1 if ARGS.quick else 3
KNEE_T1, KNEE_DT = 6.0, 0.05  # s; examples/slider-knee-sweep.toml: 121 samples per design
FOUR_BAR_DT = 1e-2 if ARGS.quick else 1e-3  # s; one crank revolution (1 s): 101 or 1001 samples
FOUR_BAR_BATCHES = (1, 64, 256) if ARGS.quick else (1, 64, 256, 4096)
FOUR_BAR_TORQUE_RTOL = 1e-10  # relative to the largest torque: both converge Newton to |Phi| < 1e-12, whose error reaches the torque amplified by the Jacobian's conditioning (1.0e-11 seen at dt = 1e-2)
PENDULUM_T1, PENDULUM_DT = 1.0, 1e-3  # s; 1000 RK4 steps per design
BATCHES = (1, 8, 64, 256) if ARGS.quick else (1, 8, 64, 256, 1024)
LOOP_DESIGNS = 4 if ARGS.quick else 16


def knee_case():
    """Slider knee: lever and guide offset in [0.035, 0.045] m (away from the locking corner)."""
    model = jaxmbd.models.slider_knee.slider_knee()
    design = Design([Variable("joints.lever-pin.points_j[1]", 0.035, 0.045), Variable("joints.mount.points_i[1]", 0.035, 0.045)])
    return model, design, Analysis("kinematics", t1=KNEE_T1, dt=KNEE_DT), Metrics(coordinate="shank.phi", joints=False)


def pendulum_case():
    """Double pendulum released horizontal: both masses in [0.5, 1.5] kg."""
    model = jaxmbd.models.double_pendulum()
    design = Design([Variable("bodies.rod1.mass", 0.5, 1.5), Variable("bodies.rod2.mass", 0.5, 1.5)])
    return model, design, Analysis("simulate", t1=PENDULUM_T1, dt=PENDULUM_DT), Metrics(coordinate="rod2.phi", singularity=False)


CASES = {"knee": knee_case, "pendulum": pendulum_case}


def four_bar_scan(bar):
    """Compile time and designs/s of the vmapped kinematic analysis of the four-bar and of the
    NumPy baseline at each batch size, run back to back; their largest torque difference."""
    model = jaxmbd.models.four_bar()
    design = Design([Variable("joints.O4.points_i[0]", 0.37, 0.43), Variable("joints.O4.points_i[1]", -0.03, 0.03)])
    pset = design.parameter_set(model)

    def torque(z):
        sol = jaxmbd.kinematics(pset.apply(None, z), 1.0, FOUR_BAR_DT, throw=False)
        return sol.driver_reactions[:, 0], sol.status

    nsteps = round(1.0 / FOUR_BAR_DT)
    rows = []
    for b in FOUR_BAR_BATCHES:
        values = design.lhs(b, seed=3)
        f = jaxmbd.jit(jax.vmap(torque))  # jax.jit with jaxmbd.compiler_options()
        repeats = 1 if b >= 4096 else REPEATS  # a 4096-design run takes tens of seconds
        compile_s, run_s = best_time(f, jnp.asarray(values), repeats=repeats)
        plain_compile_s, plain_run_s = best_time(jax.jit(jax.vmap(torque)), jnp.asarray(values), repeats=repeats)
        torques, status = jax.device_get(f(jnp.asarray(values)))
        start = time.perf_counter()
        reference = four_bar_torques(values, np.asarray(model.q0), FOUR_BAR_DT, nsteps)
        numpy_s = time.perf_counter() - start
        difference = float(np.max(np.abs(torques - reference)) / np.max(np.abs(reference)))
        if np.any(status != 0) or not difference < FOUR_BAR_TORQUE_RTOL:
            raise RuntimeError(f"four-bar batch {b}: status {np.unique(status)}, torque difference {difference:.3g} relative")
        rows.append({"batch": b, "compile_s": round(compile_s - run_s, 3), "run_s": round(run_s, 5),
                     "designs_per_s": round(b / run_s, 2), "plain_jax_jit_compile_s": round(plain_compile_s - plain_run_s, 3),
                     "plain_jax_jit_designs_per_s": round(b / plain_run_s, 2), "numpy_run_s": round(numpy_s, 5),
                     "numpy_designs_per_s": round(b / numpy_s, 2), "ratio_over_numpy": round(numpy_s / run_s, 2),
                     "torque_difference_relative": difference})  # fmt: skip
        bar.update(1)
    return rows


def _sharded(values):
    devices = jax.local_devices()
    sharding = NamedSharding(Mesh(np.array(devices), ("designs",)), PartitionSpec("designs"))
    return jax.device_put(jnp.asarray(values), sharding)


def batch_scan(case, batches, bar):
    """Compile time and designs/s of the vmapped evaluator at each batch size."""
    model, design, analysis, metrics = CASES[case]()
    rows = []
    for b in batches:
        f = evaluator(model, design, analysis, metrics)
        b = max(b, jax.local_device_count()) // jax.local_device_count() * jax.local_device_count()
        compile_s, run_s = best_time(f, _sharded(design.lhs(b, seed=1)), repeats=REPEATS)
        rows.append({"batch": b, "compile_s": round(compile_s, 3), "run_s": round(run_s, 5), "designs_per_s": round(b / run_s, 2)})
        bar.update(1)
    return rows


def loop_baseline(case, n):
    """A Python loop of single jitted runs (the batch-1 evaluator) over n designs."""
    model, design, analysis, metrics = CASES[case]()
    f = evaluator(model, design, analysis, metrics)
    values = design.lhs(n, seed=2)
    start = time.perf_counter()
    jax.block_until_ready(f(jnp.asarray(values[:1])))
    compile_s = time.perf_counter() - start
    start = time.perf_counter()
    for z in values:
        jax.block_until_ready(f(jnp.asarray(z[None])))
    loop_s = time.perf_counter() - start
    return {"designs": n, "compile_s": round(compile_s, 3), "run_s": round(loop_s, 4), "designs_per_s": round(n / loop_s, 3)}


def numpy_pendulum(n):
    """The NumPy port (plain RK4 loop) over n designs."""
    _, design, _, _ = pendulum_case()
    values = design.lhs(n, seed=2)
    nsteps = round(PENDULUM_T1 / PENDULUM_DT)
    start = time.perf_counter()
    for m1, m2 in values:
        simulate_numpy(nsteps, PENDULUM_DT, m1=m1, m2=m2)
    run_s = time.perf_counter() - start
    return {"designs": n, "run_s": round(run_s, 4), "designs_per_s": round(n / run_s, 3)}


def device_scaling(case, batch):
    """designs/s at `batch` with 1, 2, 4 forced CPU devices (one subprocess each)."""
    out = []
    for n in (1, 2, 4):
        env = {**os.environ, "XLA_FLAGS": f"--xla_force_host_platform_device_count={n}", "JAX_PLATFORMS": "cpu"}
        cmd = [sys.executable, __file__, "--child", case, "--batch", str(batch)] + (["--quick"] if ARGS.quick else [])
        done = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
        out.append({"devices": n, **json.loads(done.stdout.strip().splitlines()[-1])})
    return out


def child():
    assert jax.local_device_count() >= 1
    row = batch_scan(ARGS.child, (ARGS.batch,), tqdm(disable=True))[0]
    print(json.dumps(row))


def main():
    scale_batch = 64 if ARGS.quick else 256
    steps = 2 * len(BATCHES) + len(FOUR_BAR_BATCHES) + 3  # batch scans, two loops, device scaling
    report = {
        "benchmark": "bench_sweep", "quick": ARGS.quick, "machine": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(), "jax": jax.__version__, "backend": jax.default_backend(),
        "four_bar": {"t1_s": 1.0, "dt_s": FOUR_BAR_DT, "pivot_range_m": 0.03},
        "knee": {"t1_s": KNEE_T1, "dt_s": KNEE_DT}, "pendulum": {"t1_s": PENDULUM_T1, "dt_s": PENDULUM_DT, "integrator": "rk4"},
    }
    with tqdm(total=steps, desc="bench_sweep", unit="run") as bar:
        report["four_bar"]["batches"] = four_bar_scan(bar)
        for case in ("knee", "pendulum"):
            report[case]["batches"] = batch_scan(case, BATCHES, bar)
            report[case]["loop_of_single_jitted_runs"] = loop_baseline(case, LOOP_DESIGNS)
            bar.update(1)
            best = report[case]["batches"][-1]
            report[case][f"speedup_batch{best['batch']}_over_loop"] = round(best["designs_per_s"] / report[case]["loop_of_single_jitted_runs"]["designs_per_s"], 2)
        report["pendulum"]["numpy_loop"] = numpy_pendulum(2 if ARGS.quick else 4)
        best = report["pendulum"]["batches"][-1]
        report["pendulum"][f"speedup_batch{best['batch']}_over_numpy"] = round(best["designs_per_s"] / report["pendulum"]["numpy_loop"]["designs_per_s"], 2)
        for case in ("knee", "pendulum"):
            report[case]["device_scaling"] = device_scaling(case, scale_batch)
        bar.update(1)
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    child() if ARGS.child else main()
