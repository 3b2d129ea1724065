"""`jaxmbd inverse-dynamics`: net joint moments of a gait trial from OpenSim files (any model,
any XML generation, or an InverseDynamicsTool setup) or a Cleveland State trial."""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import time
from typing import Any

import numpy as np

from jaxmbd import ConfigurationError
from jaxmbd.files import figure, save_figure, write_atomic

DESCRIPTION = """Net joint moments of a recorded gait trial.
OpenSim form (--setup SETUP.xml, or --ik with --model and --external-loads or --grf): the
sagittal multibody model of any OpenSim model (2.x, 3.x or 4.x XML), driven by the coordinates as
OpenSim's InverseDynamicsTool processes them; writes DIR/inverse_dynamics.sto (OpenSim's column
names and signs), DIR/inverse_dynamics.csv (units in the column names) and DIR/report.json (the
settings used, every warning, the deviation from the plane); --reference adds r and RMS per column
and PNG plots. Several setups (--setup A.xml B.xml ...) run in one batch (the engine compiled once
per model structure and length bucket): each trial's files go to DIR/NNN_STEM/ (NNN its place on
the command line, STEM its setup's file name) and DIR/report.json lists them. Cleveland State
form (--trial csu): the driven thigh-shank-foot leg on the embedded trial (or --data FILE, with
its --mass); writes DIR/inverse_dynamics_csu.csv, DIR/report.json and, with a reference table,
r, RMS and a PNG plot."""


def yes_no(text: str) -> bool:
    """yes/true/1 or no/false/0 of a command-line option."""
    value = text.strip().lower()
    if value in ("yes", "true", "1"):
        return True
    if value in ("no", "false", "0"):
        return False
    raise argparse.ArgumentTypeError(f"expected yes or no, got {text!r}")


def add_parser(commands):
    ids = commands.add_parser("inverse-dynamics", help="net joint moments of a gait trial (OpenSim files or a CSU trial)",
                              description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    ids.add_argument("--setup", metavar="SETUP.xml", nargs="+", help="an OpenSim InverseDynamicsTool setup: model, coordinates, loads, "
                     "time range, cut-off (its paths are relative to its folder); the options below override it. Several: one batch")  # fmt: skip
    ids.add_argument("--ik", metavar="FILE.mot", help="OpenSim coordinates: IK .mot or states .sto")
    ids.add_argument("--grf", metavar="FILE.mot", help="ground reactions; without --external-loads each force group goes to the "
                     "body nearest its centre of pressure")  # fmt: skip
    ids.add_argument("--external-loads", metavar="FILE.xml", help="OpenSim ExternalLoads: which columns act on which body "
                     "(its <datafile> is used unless --grf is given)")  # fmt: skip
    ids.add_argument("--model", metavar="FILE.osim", help="the OpenSim model (.osim, any XML generation)")
    ids.add_argument("--t0", type=float, metavar="T0", help="start time (s); default the first coordinate sample (or the setup's)")
    ids.add_argument("--t1", type=float, metavar="T1", help="end time (s); default the last coordinate sample (or the setup's)")
    ids.add_argument("--in-degrees", type=yes_no, metavar="yes|no",
                     help="the coordinates' angle unit, when the file does not say or says it wrongly")  # fmt: skip
    ids.add_argument("--trial", choices=("csu",), help="a Cleveland State planar trial instead of OpenSim files")
    ids.add_argument("--data", metavar="FILE", help="with --trial csu: a rawdata.txt-format file (default: the embedded trial)")
    ids.add_argument("--mass", type=float, metavar="KG", help="body mass (CSU: default 67.2 kg; OpenSim: the plausibility checks, "
                     "default the model's mass)")  # fmt: skip
    ids.add_argument("--cutoff", type=float, metavar="HZ", help="low-pass cut-off of the coordinates (default 6 Hz, or the setup's; "
                     "OpenSim form: negative for none)")  # fmt: skip
    ids.add_argument("--refresults-settings", action="store_true",
                     help="with --trial csu: the settings the lab's refresults_leg2d.tsv was made with (a 4 Hz cut-off and the "
                          "foot's mass and gyration fractions on every segment) instead of Winter's fractions at --cutoff")
    ids.add_argument("--reference", metavar="FILE", help="reference result: an OpenSim ID .sto, or a leg2d table (--trial csu)")
    ids.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    ids.set_defaults(run=run)
    return ids


def run(args):
    if args.mass is not None and not args.mass > 0:
        raise ConfigurationError(f"inverse-dynamics: --mass must be positive, got {args.mass}")
    if args.trial is None:
        if args.setup is None:
            missing = [f"--{k}" for k in ("ik", "model") if getattr(args, k) is None]
            if missing:
                raise ConfigurationError(f"inverse-dynamics: {', '.join(missing)} required (or --setup, or --trial csu)")
        for k in ("data", "refresults_settings"):
            if getattr(args, k) not in (None, False):
                raise ConfigurationError(f"inverse-dynamics: --{k.replace('_', '-')} goes with --trial csu")
    else:
        given = [f"--{k.replace('_', '-')}" for k in ("setup", "ik", "grf", "external_loads", "model", "t0", "t1", "in_degrees")
                 if getattr(args, k) is not None]  # fmt: skip
        if given:
            raise ConfigurationError(f"inverse-dynamics: {', '.join(given)} cannot be used with --trial {args.trial}")
    if args.cutoff is not None and args.trial is not None and not args.cutoff > 0:
        raise ConfigurationError(f"inverse-dynamics: --cutoff must be positive, got {args.cutoff}")
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    use_compilation_cache()
    (_csu if args.trial == "csu" else _opensim)(args, out)


def cache_dir() -> pathlib.Path:
    """The per-user cache folder: $XDG_CACHE_HOME/jaxmbd, else ~/.cache/jaxmbd."""
    return pathlib.Path(os.environ.get("XDG_CACHE_HOME") or pathlib.Path.home() / ".cache") / "jaxmbd"


def use_compilation_cache() -> None:
    """Keep programs on disk so that a later run on a model of the same structure loads them
    instead of tracing and compiling them again (both caches are keyed by the program's
    structure, never by the trial's values): the traced programs in `cache_dir()`/programs
    (`batched.use_program_cache`), XLA's compiled ones (all, however quickly they compile) in
    `cache_dir()`/xla unless the user has set a JAX cache folder (jax_compilation_cache_dir, or JAX_COMPILATION_CACHE_DIR). The command
    line is an application and may set this; the library never does."""
    import jax

    from .batched import use_program_cache

    if not jax.config.values["jax_compilation_cache_dir"]:
        jax.config.update("jax_compilation_cache_dir", str(cache_dir() / "xla"))
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)  # the small eager ones too: loading beats compiling
    use_program_cache(cache_dir() / "programs")


def _environment():
    import jax

    from jaxmbd import __version__

    device = jax.devices()[0]
    return dict(jaxmbd_version=__version__, jax_version=jax.__version__, device=str(device), platform=device.platform)


def _write_json(path, report):
    write_atomic(path, json.dumps(report, indent=2, default=float) + "\n")


def plot_panels(path, time, panels, title):
    """PNG of panels [(label, ours, reference or None)] against time (a `Figure` of the object
    API, so the command run in-process leaves the caller's matplotlib backend alone), written
    atomically."""
    ncol = 3
    nrow = -(-len(panels) // ncol)
    fig, axes = figure((4 * ncol, 2.6 * nrow), nrow, ncol, squeeze=False)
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
    save_figure(fig, path, dpi=80)


def _opensim(args, out):
    from jaxmbd.datasets import read_storage

    from .opensim_id import opensim_inverse_dynamics

    if args.setup is not None and len(args.setup) > 1:
        _opensim_batch(args, out)
        return
    result = opensim_inverse_dynamics(
        args.model, args.ik, external_loads=args.external_loads, grf=args.grf, setup=None if args.setup is None else args.setup[0],
        t0=args.t0, t1=args.t1, cutoff=args.cutoff, in_degrees=args.in_degrees, mass=args.mass,
    )  # fmt: skip
    report = dict(result.report)
    report["outputs"] = result.write(out)
    if args.reference:
        report["reference"] = args.reference
        report["comparison"] = result.compare(args.reference)
        ref = read_storage(args.reference)
        rows = np.asarray([int(np.argmin(np.abs(np.asarray(ref.time) - t))) for t in result.time])
        for group, suffix in (("moments", "_moment"), ("forces", "_force")):
            names = [c for c in result.columns if c.endswith(suffix)]
            if not names:
                continue
            panels = [(c, result.column(c), np.asarray(ref.column(c))[rows] if c in ref.columns else None) for c in names]
            png = f"inverse_dynamics_{group}.png"
            plot_panels(out / png, result.time, panels, "inverse dynamics vs reference")
            report["outputs"].append(png)
    report.update(_environment())
    _write_json(out / "report.json", report)
    print(f"wrote {out / 'inverse_dynamics.sto'} ({len(result.time)} samples, {len(result.columns)} columns, "
          f"{len(result.warnings)} warning(s) in report.json)")  # fmt: skip


def _opensim_batch(args, out):
    """Several setups in one `opensim_inverse_dynamics_batch`: each trial's outputs and report in
    its own folder, their list in `out`/report.json."""
    from .opensim_id import opensim_inverse_dynamics_batch

    one_trial = [f"--{k.replace('_', '-')}" for k in ("ik", "grf", "external_loads", "model", "reference") if getattr(args, k) is not None]
    if one_trial:
        raise ConfigurationError(f"inverse-dynamics: {', '.join(one_trial)} name(s) one trial's files; with several --setup files "
                                 "each setup names its own")  # fmt: skip
    settings = dict(t0=args.t0, t1=args.t1, cutoff=args.cutoff, in_degrees=args.in_degrees, mass=args.mass)
    results = opensim_inverse_dynamics_batch([dict(setup=setup, **settings) for setup in args.setup])
    environment, trials = _environment(), []
    for k, (setup, result) in enumerate(zip(args.setup, results)):
        folder = f"{k:03d}_{pathlib.Path(setup).stem}"
        report = dict(result.report)
        report["outputs"] = result.write(out / folder)
        _write_json(out / folder / "report.json", report | environment)
        trials.append({"setup": str(setup), "folder": folder, "samples": len(result.time), "warnings": len(result.warnings)})
    _write_json(out / "report.json", {"analysis": "inverse-dynamics", "form": "opensim, several setups in one batch", "trials": trials,
                                      **environment})  # fmt: skip
    print(f"wrote {len(trials)} trials to {out}/NNN_<setup>/inverse_dynamics.sto ({sum(t['warnings'] for t in trials)} warning(s) "
          "in their report.json files)")  # fmt: skip


def _default_csu_reference():
    """The lab's leg2d regression table of the embedded trial in the offline mirror
    ($JAXMBD_DATA_MIRROR), if there is one."""
    from jaxmbd.datasets import mirror_dir

    mirror = mirror_dir()
    path = None if mirror is None else mirror / "csu-gait2d-subject7" / "refresults_leg2d.tsv"
    return str(path) if path is not None and path.is_file() else None


def _csu_checks(trial, mass: float) -> None:
    """Refuse ground reactions beyond body weight limits; warn about missing marker values."""
    import warnings

    from jaxmbd.datasets import DataWarning

    from .checks import check_ground_reactions
    from .csu_leg import GRAVITY

    check_ground_reactions(f"{trial.source}: {trial.plate}", trial.time, trial.force, mass, GRAVITY)
    missing = int(trial.header.get("missing_values", "0"))
    if missing:
        warnings.warn(DataWarning(trial.source, None, None, f"{missing} marker value(s) missing (NaN or the lab's (0, 0)) "
                                  f"in {trial.header.get('missing_span', '')}; the marker filter interpolates across them"), stacklevel=2)  # fmt: skip


def _csu(args, out):
    from jaxmbd.biomech import csu_leg

    mass = csu_leg.MASS if args.mass is None else args.mass
    cutoff = 6.0 if args.cutoff is None else args.cutoff
    if args.data is not None and not pathlib.Path(args.data).is_file():
        raise OSError(f"--data {args.data}: no such file")
    settings: dict[str, Any] = dict(cutoff=cutoff)
    if args.refresults_settings:
        settings = dict(cutoff=csu_leg.REFERENCE_CUTOFF, fractions=csu_leg.REFERENCE_FRACTIONS)
    trial = csu_leg.load_trial(args.data)
    _csu_checks(trial, mass)
    start = time.perf_counter()
    result = csu_leg.inverse_dynamics_csu(trial, mass, **settings)
    run_s = time.perf_counter() - start
    csv_path = out / "inverse_dynamics_csu.csv"
    result.write_csv(csv_path)
    report: dict[str, Any] = dict(analysis="inverse-dynamics", form="csu", data=args.data or "embedded csu-gait2d-subject7", mass_kg=mass,
                  cutoff_hz=settings["cutoff"], segment_fractions=settings.get("fractions", csu_leg.WINTER), samples=len(result.time),
                  t0=float(result.time[0]), t1=float(result.time[-1]), run_s=run_s, columns=["time_s", *csu_leg.COLUMNS],
                  outputs=[csv_path.name])  # fmt: skip
    reference = args.reference or (_default_csu_reference() if args.data is None else None)
    if reference:
        report["reference"] = reference
        report["comparison"] = csu_leg.compare_reference(result, reference)
        t_ref, ref = csu_leg.read_reference(reference)
        rows = np.asarray([int(np.argmin(np.abs(t_ref - t))) for t in result.time])
        ours = result.columns()
        names = [c for c in csu_leg.COLUMNS if "moment" in c or "_F" in c]
        plot_panels(out / "inverse_dynamics_csu.png", result.time, [(c, ours[c], ref[c][rows]) for c in names], "CSU leg inverse dynamics vs reference")
        report["outputs"].append("inverse_dynamics_csu.png")
    report.update(_environment())
    _write_json(out / "report.json", report)
