"""Command line: `jaxmbd simulate` and `jaxmbd kinematics` on a model file or a zoo name,
`jaxmbd inverse-dynamics` on gait trials, `jaxmbd fit` and `jaxmbd sweep` (in `jaxmbd.fitting`).

`simulate` and `kinematics` write a CSV with one row per time step from t = 0 to t1 inclusive (columns `t`, then
`<body>.x`, `<body>.y`, `<body>.phi` per body in file order; kinematics adds one
`<driver>.reaction` per driver) and optionally a JSON report with timings and diagnostics.
"""

import argparse
import json
import pathlib
import sys
import time
import traceback
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from . import __version__
from ._checks import check_model_values
from ._compile import jit
from ._diagnostics import energy, max_constraint_violation
from ._errors import ConfigurationError, ModelError, SimulationError
from ._integrate import energy_scale, simulate
from ._kinematics import assemble, kinematics
from ._options import ENERGY_TOLERANCE, Checks
from ._solution import RESULTS
from ._solvers import SOLVERS
from .io import load_model, zoo_names, zoo_path
from .files import write_atomic, write_csv

USAGE_MODEL = "model file (TOML) or the name of a shipped zoo model, e.g. double-pendulum"


def _parser(command=None):
    """The parser of every command, or with `command` = "inverse-dynamics" of that one alone
    (so that its runs do not import the fitting and sweep command lines)."""
    parser = argparse.ArgumentParser(prog="jaxmbd", description="Planar multibody dynamics in JAX (float64).")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    sim = commands.add_parser("simulate", help="forward dynamics from assembled initial conditions",
                              description="Forward dynamics (Baumgarte-stabilised) from assembled initial conditions.")
    kin = commands.add_parser("kinematics", help="kinematic analysis of a fully driven (zero-dof) model",
                              description="Kinematic and inverse-dynamic analysis of a fully driven model.")
    for sub in (sim, kin):
        sub.add_argument("model", metavar="MODEL", help=USAGE_MODEL)
        sub.add_argument("--t1", type=float, required=True, metavar="T", help="end time (s); the run starts at 0")
        sub.add_argument("--dt", type=float, required=True, metavar="DT",
                         help="time step (s); t1/dt must be a whole number")
        sub.add_argument("--out", required=True, metavar="FILE.csv", help="CSV output, one row per time step")
        sub.add_argument("--report", metavar="FILE.json", help="JSON report: timings, violation, sizes")
    sim.add_argument("--integrator", default="rk4", choices=tuple(SOLVERS), help="integrator (default rk4)")
    sim.add_argument("--alpha", type=float, metavar="A", help="Baumgarte alpha (1/s), overrides the model's")
    sim.add_argument("--beta", type=float, metavar="B", help="Baumgarte beta (1/s), overrides the model's")
    sim.add_argument("--energy-tolerance", type=float, default=ENERGY_TOLERANCE, metavar="TOL",
                     help="trust check: warn when the energy balance error exceeds TOL times the run's energy scale "
                     f"(default {ENERGY_TOLERANCE:g})")
    sim.set_defaults(run=_simulate)
    kin.set_defaults(run=_kinematics)
    from .biomech.cli import add_parser as add_inverse_dynamics_parser

    add_inverse_dynamics_parser(commands)
    if command == "inverse-dynamics":
        return parser
    from jaxmbd.fitting.cli import add_parser as add_fit_parser
    from jaxmbd.fitting.sweep.cli import add_parser as add_sweep_parser

    add_fit_parser(commands)
    add_sweep_parser(commands)
    return parser


#: Errors of the input or the analysis: one line on stderr and exit 2 (anything else is a bug).
EXPECTED_ERRORS = (ModelError, SimulationError, ValueError, OSError)
REPORT_TO = "the jaxmbd developers"


def main(argv=None) -> int:
    """Run the command line on `argv` (default `sys.argv[1:]`); returns the exit code: 0; 2
    after one line `jaxmbd: error: ...` on stderr for an expected error (`EXPECTED_ERRORS`:
    bad input or a failed analysis); 130 on Ctrl-C; 1 with a traceback for a bug."""
    words = sys.argv[1:] if argv is None else list(argv)
    args = _parser(words[0] if words else None).parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    with warnings.catch_warnings():
        warnings.showwarning = _show_warning
        try:
            args.run(args)
        except EXPECTED_ERRORS as e:
            print(f"jaxmbd: error: {_one_line(e)}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print("jaxmbd: interrupted", file=sys.stderr)
            return 130
        except Exception:  # a bug: show where, and ask for a report
            traceback.print_exc()
            command = " ".join(["jaxmbd", *(sys.argv[1:] if argv is None else argv)])
            print(f"jaxmbd: internal error, please report it to {REPORT_TO} with the command line: {command}", file=sys.stderr)
            return 1
    return 0


def _one_line(e: BaseException) -> str:
    """The message of an expected error on one line (an OSError as `file: reason`)."""
    text = f"{e.filename}: {e.strerror.lower()}" if isinstance(e, OSError) and e.filename and e.strerror else str(e)
    return " ".join(text.split()) or type(e).__name__


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """Warnings as one line each on stderr (the reports list them too)."""
    print(f"jaxmbd: warning: {' '.join(str(message).split())}", file=sys.stderr)


def _load(spec):
    """A model from a file path, or from a zoo name such as "double-pendulum"."""
    path = pathlib.Path(spec)
    if not path.exists():
        if spec.removesuffix(".toml") not in zoo_names():
            raise ConfigurationError(f"{spec}: no such model file, nor a zoo model of that name; zoo models are {zoo_names()}")
        path = zoo_path(spec)
    return load_model(path)


def _timed(analysis, model):
    """Compile `analysis(model)` ahead of time, then run it once: (result, compile_s, run_s)."""
    start = time.perf_counter()
    compiled = jit(analysis).lower(model).compile()
    compile_s = time.perf_counter() - start
    start = time.perf_counter()
    result = jax.block_until_ready(compiled(model))
    return result, compile_s, time.perf_counter() - start


def _simulate(args):
    model = _load(args.model)
    for key in ("alpha", "beta"):
        if getattr(args, key) is not None:
            model = model.replace(**{key: jnp.asarray(getattr(args, key))})
    check_model_values(model, f"simulate {args.model}")
    q, qd, converged = jit(assemble)(model)
    if not bool(converged):
        raise SimulationError(f"{args.model}: assembly of the initial conditions did not converge")
    model = model.replace(q0=q, qd0=qd)
    checks = Checks(energy_tolerance=args.energy_tolerance)
    run = lambda m: simulate(m, args.t1, args.dt, solver=SOLVERS[args.integrator], checks=checks, throw=False)
    sol, compile_s, run_s = _timed(run, model)
    sol.raise_for_status()
    _write_csv(args.out, sol, reactions=False)
    energies = energy(model, sol)
    extras = dict(integrator=args.integrator, alpha=float(model.alpha), beta=float(model.beta),
                  energy_balance_max_J=float(np.max(np.abs(np.asarray(energies["balance"])))),
                  energy_scale_J=float(energy_scale(energies)), energy_tolerance=args.energy_tolerance)  # fmt: skip
    _write_report(args, model, sol, compile_s, run_s, "simulate", extras)


def _kinematics(args):
    model = _load(args.model)
    check_model_values(model, f"kinematics {args.model}")
    sol, compile_s, run_s = _timed(lambda m: kinematics(m, args.t1, args.dt, throw=False), model)
    sol.raise_for_status()
    _write_csv(args.out, sol, reactions=True)
    _write_report(args, model, sol, compile_s, run_s, "kinematics", {})


def _write_csv(path, sol, reactions):
    header = ["t"] + [f"{b}.{c}" for b in sol.body_names for c in ("x", "y", "phi")]
    columns = [np.asarray(sol.t)[:, None], np.asarray(sol.q).reshape(len(sol.t), -1)]
    if reactions:
        header += [f"{d}.reaction" for d in sol.driver_names]
        columns.append(np.asarray(sol.driver_reactions).reshape(len(sol.t), -1))
    pathlib.Path(path).parent.mkdir(parents=True, exist_ok=True)
    rows = (map(repr, row) for row in np.concatenate(columns, axis=1).tolist())  # shortest strings that round-trip float64
    write_csv(path, header, rows, lineterminator="\n")


def _write_report(args, model, sol, compile_s, run_s, analysis, extras):
    if not args.report:
        return
    device = jax.devices()[0]
    report = dict(
        analysis=analysis, model=args.model, steps=len(sol.t) - 1, samples=len(sol.t), t1=args.t1, dt=args.dt,
        compile_s=compile_s, run_s=run_s, max_constraint_violation=max_constraint_violation(sol),
        max_velocity_violation=float(np.max(np.asarray(sol.velocity_violation))),
        status=RESULTS.messages[int(sol.status)], nbody=model.nbody, nconstraints=model.nconstraints,
        ndof=model.ndof, **extras, jaxmbd_version=__version__, jax_version=jax.__version__,
        device=str(device), platform=device.platform,
    )
    pathlib.Path(args.report).parent.mkdir(parents=True, exist_ok=True)
    write_atomic(args.report, json.dumps(report, indent=2) + "\n")


if __name__ == "__main__":
    sys.exit(main())
