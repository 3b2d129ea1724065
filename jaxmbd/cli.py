"""Command line: `jaxmbd simulate` and `jaxmbd kinematics` on a model file or a zoo name,
`jaxmbd inverse-dynamics` on gait trials, `jaxmbd fit` and `jaxmbd sweep` (in `jaxmbd.fitting`).

`simulate` and `kinematics` write a CSV with one row per time step from t = 0 to t1 inclusive (columns `t`, then
`<body>.x`, `<body>.y`, `<body>.phi` per body in file order; kinematics adds one
`<driver>.reaction` per driver) and optionally a JSON report with timings and diagnostics.
"""

import argparse
import csv
import json
import pathlib
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from . import __version__
from ._diagnostics import max_constraint_violation
from ._errors import ModelError, SimulationError
from ._integrate import INTEGRATORS, simulate
from ._kinematics import assemble, kinematics
from ._solution import RESULTS
from .io import load_model, zoo_names, zoo_path

USAGE_MODEL = "model file (TOML) or the name of a shipped zoo model, e.g. double-pendulum"


def _parser():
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
    sim.add_argument("--integrator", default="rk4", choices=INTEGRATORS, help="integrator (default rk4)")
    sim.add_argument("--alpha", type=float, metavar="A", help="Baumgarte alpha (1/s), overrides the model's")
    sim.add_argument("--beta", type=float, metavar="B", help="Baumgarte beta (1/s), overrides the model's")
    sim.set_defaults(run=_simulate)
    kin.set_defaults(run=_kinematics)
    _inverse_dynamics_parser(commands)
    from .fitting.cli import add_parser as add_fit_parser
    from .fitting.sweep_cli import add_parser as add_sweep_parser

    add_fit_parser(commands)
    add_sweep_parser(commands)
    return parser


def main(argv=None) -> int:
    """Run the command line on `argv` (default `sys.argv[1:]`); returns the exit code
    (0, or 2 after printing `jaxmbd: error: ...` to stderr)."""
    args = _parser().parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    try:
        args.run(args)
    except (ModelError, SimulationError, ValueError, OSError) as e:
        print(f"jaxmbd: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    return 0


def _load(spec):
    """A model from a file path, or from a zoo name such as "double-pendulum"."""
    path = pathlib.Path(spec)
    if not path.exists():
        if spec.removesuffix(".toml") not in zoo_names():
            raise ModelError(f"{spec}: no such model file, nor a zoo model of that name; zoo models are {zoo_names()}")
        path = zoo_path(spec)
    return load_model(path)


def _timed(analysis, model):
    """Compile `analysis(model)` ahead of time, then run it once: (result, compile_s, run_s)."""
    start = time.perf_counter()
    compiled = jax.jit(analysis).lower(model).compile()
    compile_s = time.perf_counter() - start
    start = time.perf_counter()
    result = jax.block_until_ready(compiled(model))
    return result, compile_s, time.perf_counter() - start


def _simulate(args):
    model = _load(args.model)
    for key in ("alpha", "beta"):
        if getattr(args, key) is not None:
            model = model.replace(**{key: jnp.asarray(getattr(args, key))})
    q, qd, converged = jax.jit(assemble)(model)
    if not bool(converged):
        raise SimulationError(f"{args.model}: assembly of the initial conditions did not converge")
    model = model.replace(q0=q, qd0=qd)
    run = lambda m: simulate(m, args.t1, args.dt, integrator=args.integrator, throw=False)
    sol, compile_s, run_s = _timed(run, model)
    sol.raise_for_status()
    _write_csv(args.out, sol, reactions=False)
    extras = dict(integrator=args.integrator, alpha=float(model.alpha), beta=float(model.beta))
    _write_report(args, model, sol, compile_s, run_s, "simulate", extras)


def _kinematics(args):
    model = _load(args.model)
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
    with open(path, "w", newline="") as f:
        csv.writer(f, lineterminator="\n").writerow(header)
        for row in np.concatenate(columns, axis=1).tolist():
            f.write(",".join(map(repr, row)) + "\n")  # shortest strings that round-trip float64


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
    with open(args.report, "w") as f:
        json.dump(report, f, indent=2)
        f.write("\n")


# inverse-dynamics -------------------------------------------------------------------------------

ID_DESCRIPTION = """Net joint moments of a recorded gait trial.
OpenSim form (--ik, --grf, --model): the 7-body sagittal model driven by the IK coordinates
(jaxmbd.gait.inverse_dynamics_trial); writes DIR/inverse_dynamics.sto (OpenSim's column names),
DIR/inverse_dynamics.csv (units in the column names) and DIR/report.json; --reference adds r and
RMS per column to the report and PNG plots. Cleveland State form (--trial csu): the driven
thigh-shank-foot leg of jaxmbd.gait_csu on the embedded trial (or --data FILE); writes
DIR/inverse_dynamics_csu.csv, DIR/report.json and, with a reference table (--reference, or the
shared refresults_leg2d.tsv when present), r and RMS and a PNG plot."""


def _inverse_dynamics_parser(commands):
    ids = commands.add_parser("inverse-dynamics", help="net joint moments of a gait trial (OpenSim files or a CSU trial)",
                              description=ID_DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    ids.add_argument("--ik", metavar="FILE.mot", help="OpenSim inverse kinematics coordinates (.mot)")
    ids.add_argument("--grf", metavar="FILE.mot", help="OpenSim ground reactions (.mot)")
    ids.add_argument("--model", metavar="FILE.osim", help="the OpenSim model (.osim)")
    ids.add_argument("--t0", type=float, metavar="T0", help="start time (s); default the first IK time (OpenSim form)")
    ids.add_argument("--t1", type=float, metavar="T1", help="end time (s); default the last IK time (OpenSim form)")
    ids.add_argument("--trial", choices=("csu",), help="a Cleveland State planar trial instead of OpenSim files")
    ids.add_argument("--data", metavar="FILE", help="with --trial csu: a rawdata.txt-format file (default: the embedded trial)")
    ids.add_argument("--mass", type=float, metavar="KG", help="with --trial csu: body mass (default 67.2 kg)")
    ids.add_argument("--cutoff", type=float, default=6.0, metavar="HZ", help="low-pass cut-off (default 6 Hz)")
    ids.add_argument("--refresults-settings", action="store_true",
                     help="with --trial csu: the settings the lab's refresults_leg2d.tsv was made with (a 4 Hz cut-off and the "
                          "foot's mass and gyration fractions on every segment) instead of Winter's fractions at --cutoff")
    ids.add_argument("--reference", metavar="FILE", help="reference result: an OpenSim ID .sto, or a leg2d table (--trial csu)")
    ids.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    ids.set_defaults(run=_inverse_dynamics)


def _inverse_dynamics(args):
    if args.trial is None:
        missing = [f"--{k}" for k in ("ik", "grf", "model") if getattr(args, k) is None]
        if missing:
            raise ValueError(f"inverse-dynamics: {', '.join(missing)} required (or --trial csu)")
        for k in ("data", "mass", "refresults_settings"):
            if getattr(args, k) not in (None, False):
                raise ValueError(f"inverse-dynamics: --{k.replace('_', '-')} goes with --trial csu")
    else:
        given = [f"--{k}" for k in ("ik", "grf", "model", "t0", "t1") if getattr(args, k) is not None]
        if given:
            raise ValueError(f"inverse-dynamics: {', '.join(given)} cannot be used with --trial {args.trial}")
        if args.mass is not None and not args.mass > 0:
            raise ValueError(f"inverse-dynamics: --mass must be positive, got {args.mass}")
    if not args.cutoff > 0:
        raise ValueError(f"inverse-dynamics: --cutoff must be positive, got {args.cutoff}")
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (_id_csu if args.trial == "csu" else _id_opensim)(args, out)


def _write_json(path, report):
    with open(path, "w") as f:
        json.dump(report, f, indent=2)
        f.write("\n")


def _environment():
    device = jax.devices()[0]
    return dict(jaxmbd_version=__version__, jax_version=jax.__version__, device=str(device), platform=device.platform)


def _plot(path, time, panels, title):
    """PNG of panels [(label, ours, reference or None)] against time (matplotlib, Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ncol = 3
    nrow = -(-len(panels) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4 * ncol, 2.6 * nrow), squeeze=False)
    for ax, (label, ours, ref) in zip(axes.ravel(), panels):
        ax.plot(time, ours, label="jaxmbd")
        if ref is not None:
            ax.plot(time, ref, "--", label="reference")
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("time (s)", fontsize=8)
    for ax in axes.ravel()[len(panels):]:
        ax.axis("off")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def _id_opensim(args, out):
    from . import gait

    for k in ("ik", "grf", "model"):
        if not pathlib.Path(getattr(args, k)).is_file():
            raise OSError(f"--{k} {getattr(args, k)}: no such file")
    _, data, _ = gait.read_table(args.ik)
    t0 = float(data[0, 0]) if args.t0 is None else args.t0
    t1 = float(data[-1, 0]) if args.t1 is None else args.t1
    if not t1 > t0:
        raise ValueError(f"inverse-dynamics: need t1 > t0, got t0={t0}, t1={t1}")
    start = time.perf_counter()
    result = gait.inverse_dynamics_trial(args.ik, args.grf, args.model, t0, t1, cutoff=args.cutoff)
    run_s = time.perf_counter() - start
    columns = gait.OUTPUT_COLUMNS
    table = result.array()
    gait.write_sto(out / "inverse_dynamics.sto", result.time, columns, table)
    units = [f"{c}_N" if c.endswith("_force") else f"{c}_Nm" for c in columns]
    np.savetxt(out / "inverse_dynamics.csv", np.column_stack([result.time, table]), delimiter=",",
               header=",".join(["time_s", *units]), comments="", fmt="%.10g")
    report = dict(analysis="inverse-dynamics", form="opensim", ik=args.ik, grf=args.grf, model=args.model,
                  t0=float(result.time[0]), t1=float(result.time[-1]), samples=len(result.time), cutoff_hz=args.cutoff,
                  run_s=run_s, columns=list(columns), outputs=["inverse_dynamics.sto", "inverse_dynamics.csv"])
    if args.reference:
        stats = gait.compare(result, args.reference)
        report["reference"] = args.reference
        report["comparison"] = stats
        cols, ref_data, _ = gait.read_table(args.reference)
        rows = np.asarray([int(np.argmin(np.abs(ref_data[:, 0] - t))) for t in result.time])
        idx = {c: i for i, c in enumerate(cols)}
        for group, names in (("moments", [c for c in columns if c.endswith("_moment")]), ("forces", [c for c in columns if c.endswith("_force")])):
            png = f"inverse_dynamics_{group}.png"
            _plot(out / png, result.time, [(c, result.moments[c], ref_data[rows, idx[c]]) for c in names], "inverse dynamics vs reference")
            report["outputs"].append(png)
    report.update(_environment())
    _write_json(out / "report.json", report)


def _default_csu_reference():
    """The lab's leg2d regression table in the shared data folder, if present."""
    here = pathlib.Path(__file__).resolve().parents[1]
    path = here.parent / "shared" / "datasets" / "csu-gait2d-subject7" / "refresults_leg2d.tsv"
    return str(path) if path.is_file() else None


def _id_csu(args, out):
    from . import gait_csu

    mass = 67.2 if args.mass is None else args.mass
    if args.data is not None and not pathlib.Path(args.data).is_file():
        raise OSError(f"--data {args.data}: no such file")
    settings = dict(cutoff=args.cutoff)
    if args.refresults_settings:
        settings = dict(cutoff=gait_csu.REFERENCE_CUTOFF, fractions=gait_csu.REFERENCE_FRACTIONS)
    start = time.perf_counter()
    result = gait_csu.inverse_dynamics_csu(args.data, mass, **settings)
    run_s = time.perf_counter() - start
    csv_path = out / "inverse_dynamics_csu.csv"
    result.write_csv(csv_path)
    report = dict(analysis="inverse-dynamics", form="csu", data=args.data or "embedded csu-gait2d-subject7", mass_kg=mass,
                  cutoff_hz=settings["cutoff"], segment_fractions=settings.get("fractions", gait_csu.WINTER), samples=len(result.time), t0=float(result.time[0]), t1=float(result.time[-1]),
                  run_s=run_s, columns=["time_s", *gait_csu.COLUMNS], outputs=[csv_path.name])
    reference = args.reference or (_default_csu_reference() if args.data is None else None)
    if reference:
        report["reference"] = reference
        report["comparison"] = gait_csu.compare_reference(result, reference)
        t_ref, ref = gait_csu.read_reference(reference)
        rows = np.asarray([int(np.argmin(np.abs(t_ref - t))) for t in result.time])
        ours = result.columns()
        names = [c for c in gait_csu.COLUMNS if "moment" in c or "_F" in c]
        _plot(out / "inverse_dynamics_csu.png", result.time, [(c, ours[c], ref[c][rows]) for c in names], "CSU leg inverse dynamics vs reference")
        report["outputs"].append("inverse_dynamics_csu.png")
    report.update(_environment())
    _write_json(out / "report.json", report)


if __name__ == "__main__":
    sys.exit(main())
