"""Parameter-identification benchmark (jaxmbd.fitting, float64, CPU): prints one JSON object.

For each of the three identification problems of `jaxmbd.fitting.problems`

- knee_swing: the swing-phase knee on the embedded Cleveland State trial (`knee_swing.fit_swing` on
  `knee_swing_data.csu_swings()`, what `jaxmbd fit` runs), 9 free parameters, output error through
  RK4 forward simulation;
- residual_loads: segment parameters from the pelvis residual loads of OpenSim's subject01 stride
  (`residual_loads.fit_residuals`), 28 free parameters, equation error by inverse dynamics; skipped
  with the reason when the data folder is absent;
- orthosis_geometry: the orthosis hinge geometry ("pivot+attachment", 4 free parameters) fitted to the
  healthy knee's tibia path along the embedded CSU stride (`orthosis_geometry.fit_geometry`);

it measures, in one run:

- `whole_problem`: wall time of the problem as a user runs it (data loading, then the fit call,
  with its start-point search and its evaluation), the first call in this process, so
  compilation included; of that, the time spent in the optimiser (`least_squares`);
- `optimizer_steady`: the same `least_squares` call repeated with the very residual function,
  start point and options the problem used (compiled functions reused): time per iteration;
- `derivatives`, at the optimiser's start point: compile (first call) and best steady-state
  time of the residual vector, its forward-mode Jacobian (what Levenberg-Marquardt uses), the
  scalar loss 0.5 |r|^2 and its reverse-mode gradient (what the optax optimisers use), the
  ratios Jacobian / residual and gradient / loss, and central finite differences of the same
  functions at the same point (2 p evaluations, p free parameters, run one after the other as
  an FD optimiser would), measured, with the speed-up of autodiff over them and their largest
  difference from it.

The problems run one after another in one process (knee_swing first), so a later one may find a
few of the engine's functions already compiled.

Run: `python benchmarks/bench_fitting.py [--quick] [--problems knee_swing,residual_loads,orthosis_geometry]
[--data DIR]`. `--quick` caps the fits at a few iterations and takes fewer repeats (a smoke run).
Timings on a shared machine are noisy: the load average is recorded before and after.
"""

import argparse
import contextlib
import json
import math
import os
import sys
import time

IMPORT_START = time.perf_counter()
import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jaxmbd.fitting import optimize  # noqa: E402
from jaxmbd.fitting.problems import knee_swing, knee_swing_data, orthosis_geometry, residual_loads  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from timing import best_time, machine_info  # noqa: E402

IMPORT_S = time.perf_counter() - IMPORT_START

HERE = os.path.dirname(os.path.abspath(__file__))
DATA = os.path.normpath(os.path.join(HERE, "..", "..", "shared", "datasets", "opensim-subject01"))
PROBLEMS = ("knee_swing", "residual_loads", "orthosis_geometry")
FILES = ("subject01_walk_IK.mot", "subject01_walk_grf.mot", "subject01.osim")
# --quick: iterations the fits are capped at
QUICK_ITER = 3


def _arguments():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help=f"fits capped at {QUICK_ITER} iterations, fewer repeats")
    parser.add_argument("--problems", default=",".join(PROBLEMS), help=f"comma-separated subset of {','.join(PROBLEMS)}")
    parser.add_argument("--data", default=DATA, help="folder with the OpenSim subject01 files (residual problem)")
    args = parser.parse_args()
    args.problems = [p.strip() for p in args.problems.split(",") if p.strip()]
    unknown = sorted(set(args.problems) - set(PROBLEMS))
    if unknown:
        parser.error(f"unknown problems {unknown}; choose from {PROBLEMS}")
    return args


class Recorder:
    """Stands in for `least_squares` in a problem module: records what the problem passes to it
    and how long it takes, then runs the real one."""

    def __init__(self):
        self.calls = []

    def __call__(self, residuals, params, **kwargs):
        start = time.perf_counter()
        result = optimize.least_squares(residuals, params, **kwargs)
        self.calls.append({"residuals": residuals, "params": params, "kwargs": kwargs, "result": result, "seconds": time.perf_counter() - start})
        return result


@contextlib.contextmanager
def recording(module):
    recorder, saved = Recorder(), module.least_squares
    module.least_squares = recorder
    try:
        yield recorder
    finally:
        module.least_squares = saved


def central_differences(fn, z, steps):
    """Central-difference derivative of fn (z (p,) -> array) at z, one evaluation after the
    other (2 p calls), as an array of shape fn(z).shape + (p,)."""
    z = np.asarray(z, float)
    columns = []
    for i, h in enumerate(steps):
        up, down = z.copy(), z.copy()
        up[i] += h
        down[i] -= h
        columns.append((np.asarray(fn(jnp.asarray(up))) - np.asarray(fn(jnp.asarray(down)))) / (2.0 * h))
    return np.stack(columns, axis=-1)


def fd_time(fn, z, steps, repeats):
    times, value = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        value = central_differences(fn, z, steps)
        times.append(time.perf_counter() - start)
    return min(times), value


def _max_rel_diff(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(a - b)) / max(float(np.max(np.abs(b))), 1e-300))


def derivatives(residuals, z, repeats, fd_repeats):
    """Residual, Jacobian, loss and gradient timings at z, and central differences of both."""
    r_fn = residuals if hasattr(residuals, "lower") else jax.jit(residuals)
    # the optimiser's own compiled forward-mode Jacobian of this residual function (cached by it)
    jac_fn = optimize._jacobian(residuals, "forward")
    # the loss as a user's optimiser sees it: the compiled residual vector, then its half sum of squares
    loss_fn = lambda z: 0.5 * jnp.sum(r_fn(z) ** 2)
    grad_fn = jax.jit(jax.grad(lambda z: 0.5 * jnp.sum(residuals(z) ** 2)))
    z = jnp.asarray(z, float)
    p = int(z.shape[0])
    out = {"free_parameters": p, "residuals": int(np.size(r_fn(z)))}
    r_c, r_s = best_time(r_fn, z, repeats=repeats)
    j_c, j_s = best_time(jac_fn, z, repeats=repeats)
    l_c, l_s = best_time(loss_fn, z, repeats=repeats)
    g_c, g_s = best_time(grad_fn, z, repeats=repeats)
    out["compile_s"] = {"residual": r_c, "jacobian_forward": j_c, "loss": l_c, "gradient_reverse": g_c}
    out["compile_note"] = (
        "first calls: the residual and its Jacobian are the optimiser's own compiled functions, already compiled in "
        "whole_problem (so about one run here); the loss's reduction and the reverse-mode gradient are compiled here"
    )
    out["run_s"] = {"residual": r_s, "jacobian_forward": j_s, "loss": l_s, "gradient_reverse": g_s}
    out["jacobian_over_residual"] = j_s / r_s
    out["gradient_over_loss"] = g_s / l_s
    # central differences of the same compiled functions, steps eps^(1/3) max(1, |z_i|)
    steps = np.cbrt(np.finfo(float).eps) * np.maximum(1.0, np.abs(np.asarray(z)))
    fd_j_s, fd_j = fd_time(r_fn, z, steps, fd_repeats)
    fd_g_s, fd_g = fd_time(loss_fn, z, steps, fd_repeats)
    out["finite_differences"] = {
        "scheme": "central, h_i = eps^(1/3) max(1, |z_i|), sequential calls",
        "evaluations": 2 * p,
        "jacobian_s": fd_j_s,
        "gradient_s": fd_g_s,
        "jacobian_speedup_of_autodiff": fd_j_s / j_s,
        "gradient_speedup_of_autodiff": fd_g_s / g_s,
        "jacobian_max_rel_diff_from_autodiff": _max_rel_diff(fd_j, jac_fn(z)),
        "gradient_max_rel_diff_from_autodiff": _max_rel_diff(fd_g, grad_fn(z)),
    }
    return out


def optimizer_steady(call, repeats):
    """The recorded `least_squares` call again (compiled functions reused): best time and per
    iteration."""
    kwargs = dict(call["kwargs"], progress=False, out=None, resume=False)
    if kwargs.get("z0") is None:
        kwargs["z0"] = call["params"].z0
    best, result = math.inf, None
    for _ in range(repeats):
        start = time.perf_counter()
        result = optimize.least_squares(call["residuals"], call["params"], **kwargs)
        best = min(best, time.perf_counter() - start)
    iterations = len(result.history)
    return {
        "run_s": best,
        "iterations": iterations,
        "per_iteration_s": best / max(iterations, 1),
        "accepted_steps": sum(h["accepted"] for h in result.history),
        "status": result.status,
    }


def run_problem(name, args, repeats, fd_repeats, lm_repeats):
    max_iter = QUICK_ITER if args.quick else None
    if name == "knee_swing":
        module = knee_swing
        start = time.perf_counter()
        train, heldout = knee_swing_data.csu_swings()
        data_s = time.perf_counter() - start
        kwargs = {} if max_iter is None else {"max_iter": max_iter}
        with recording(module) as rec:
            start = time.perf_counter()
            fit = knee_swing.fit_swing(train, heldout, progress=False, **kwargs)
            fit_s = time.perf_counter() - start
        result = fit.result
        extra = {"call": "knee_swing.fit_swing(*knee_swing_data.csu_swings())", "train_rmse_deg": fit.report["train_rmse_deg"], "heldout_rmse_deg": fit.report["heldout_rmse_deg"]}
    elif name == "residual_loads":
        files = [os.path.join(args.data, f) for f in FILES]
        missing = [f for f in files if not os.path.isfile(f)]
        if missing:
            return {"skipped": f"data not found: {missing} (give the folder with --data)"}
        module = residual_loads
        kwargs = {} if max_iter is None else {"max_iter": max_iter}
        with recording(module) as rec:
            start = time.perf_counter()
            result, report = residual_loads.fit_residuals(*files, progress=False, **kwargs)
            fit_s = time.perf_counter() - start
        data_s = 0.0  # inside fit_residuals (residual_problem)
        extra = {"call": "residual_loads.fit_residuals(IK, GRF, osim) on opensim-subject01", "samples": report["samples"]}
    else:
        module = orthosis_geometry
        start = time.perf_counter()
        t, theta = orthosis_geometry.stride_flexion()
        data_s = time.perf_counter() - start
        kwargs = {} if max_iter is None else {"max_iter": max_iter}
        with recording(module) as rec:
            start = time.perf_counter()
            result, _, report, _ = orthosis_geometry.fit_geometry(t, theta, "pivot+attachment", **kwargs)
            fit_s = time.perf_counter() - start
        extra = {"call": "orthosis_geometry.fit_geometry(*orthosis_geometry.stride_flexion(), 'pivot+attachment')", "samples": len(t), "deviation_after": report["after"]["deviation"]}
    call = rec.calls[-1]
    out = {
        **extra,
        "whole_problem": {
            "wall_s": data_s + fit_s,
            "data_s": data_s,
            "fit_call_s": fit_s,
            "optimizer_s": sum(c["seconds"] for c in rec.calls),
            "iterations": len(result.history),
            "status": result.status,
            "note": "first call of this problem in this process, compilation included; imports (import_s), file writing and plots excluded",
        },
    }
    out["optimizer_steady"] = optimizer_steady(call, lm_repeats)
    # at the optimiser's start point (at the optimum the gradient vanishes and FD errors dominate it)
    z0 = call["kwargs"].get("z0")
    out["derivatives"] = {"at": "the optimiser's start point", **derivatives(call["residuals"], call["params"].z0 if z0 is None else z0, repeats, fd_repeats)}
    return out


def main():
    args = _arguments()
    repeats, fd_repeats, lm_repeats = (2, 1, 1) if args.quick else (5, 3, 1)
    started = time.perf_counter()
    out = {
        "machine": {
            **machine_info(),
            "python": sys.version.split()[0],
            "loadavg_start": list(os.getloadavg()),
        },
        "import_s": IMPORT_S,
        "settings": {
            "quick": args.quick,
            "dtype": "float64",
            "repeats": repeats,
            "fd_repeats": fd_repeats,
            "optimizer_repeats": lm_repeats,
            "max_iter": QUICK_ITER if args.quick else "the problem's default",
        },
        "note": "wall-clock timings on a shared machine: noisy under load (see loadavg); steady-state figures are the best of the repeats",
        "problems": {},
    }
    for name in args.problems:
        out["problems"][name] = run_problem(name, args, repeats, fd_repeats, lm_repeats)
    out["machine"]["loadavg_end"] = list(os.getloadavg())
    out["total_s"] = time.perf_counter() - started
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
