"""`jaxmbd sweep CONFIG.toml --out DIR [--resume] [--plots-only]`: a design sweep from a TOML config.

Config keys (see docs/sweeps.md): `model` (zoo name or model file, relative paths from the
config's folder), `chunk` (designs per vmapped call, default 64), `[[force]]` (force elements
added to the model: `type` a `ModelBuilder` method "spring_damper" | "rotational_spring_damper"
and its arguments), `[analysis]` (type "kinematics" | "simulate" | "inverse_dynamics", t1, dt,
t0, integrator, max_violation, min_margin, max_jump; `[analysis.motion]` body, file or source =
"csu-stride", scale, offset), `[[design]]` (path, min, max, n for the grid, name, unit),
`[sampler]` (kind "grid" | "random" | "lhs" | "table", n, seed, file), `[metrics]` (coordinate,
drivers, joints, power, singularity; `[[metrics.tracking]]` coordinate, file, name), `[plots]`
(see `sweep_plots`) and `[optimize]` (see `design_opt`). Writes DIR/sweep.csv, DIR/units.json,
DIR/sweep_meta.json (the configuration's fingerprint), the plots and DIR/optimized.csv. A DIR
holding a sweep of another configuration is refused, with or without --resume (see `sweep_store`).
"""

import pathlib
import tomllib

import numpy as np

from jaxmbd import ModelBuilder, ModelError
from jaxmbd.io import load_model
from jaxmbd.io.toml_model import zoo_names, zoo_path

from .sweep import Analysis, Design, Metrics, Motion, Tracking, Variable, sweep

DEFAULT_OUT = "sweep-output"
FORCE_TYPES = ("spring_damper", "rotational_spring_damper")


def add_parser(commands):
    parser = commands.add_parser(
        "sweep", help="run one analysis on many designs of a model (vmapped, sharded, resumable)",
        description="Batched design sweep from a TOML config: one CSV row of metrics and status per design.",
    )
    parser.add_argument("config", metavar="CONFIG.toml", help="sweep configuration (see docs/sweeps.md)")
    parser.add_argument("--out", default=DEFAULT_OUT, metavar="DIR", help=f"output folder (default ./{DEFAULT_OUT})")
    parser.add_argument("--resume", action="store_true", help="keep the rows already in DIR/sweep.csv, run the rest (refused if the configuration changed)")
    parser.add_argument("--plots-only", action="store_true", help="only redraw the [plots] of an existing DIR/sweep.csv")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(run=run)
    return parser


def _model(spec, folder):
    path = pathlib.Path(spec)
    if not path.is_absolute() and (folder / path).exists():
        path = folder / path
    if not path.exists():
        if spec.removesuffix(".toml") not in zoo_names():
            raise ModelError(f"{spec}: no such model file, nor a zoo model of that name; zoo models are {zoo_names()}")
        path = zoo_path(spec)
    return load_model(path)


def add_forces(model, forces, where="[[force]]"):
    """`model` with force elements added: each a dict with `type` in FORCE_TYPES and the
    `ModelBuilder` method's keyword arguments (bodies by name, points in body frames)."""
    if not forces:
        return model
    helper = ModelBuilder()
    for name in model.body_names:
        helper.body(name, 1.0, 1.0, (0.0, 0.0, 0.0))
    for spec in forces:
        spec = dict(spec)
        kind = spec.pop("type", None)
        if kind not in FORCE_TYPES:
            raise ModelError(f"{where}: type must be one of {FORCE_TYPES}, got {kind!r}")
        try:
            getattr(helper, kind)(**spec)
        except TypeError as e:
            raise ModelError(f"{where}: {e}") from None
    return model.replace(forces=tuple(model.forces) + tuple(helper.build().forces))


def _make(cls, table, path, where):
    try:
        return cls(**table)
    except TypeError as e:
        raise ModelError(f"{path}: {where}: {e}") from None


def read_series(file):
    """(t, value) tuples from a CSV whose first two columns are time (s) and a value, header first."""
    data = np.loadtxt(file, delimiter=",", skiprows=1, ndmin=2)
    if data.shape[1] < 2 or len(data) < 2:
        raise ModelError(f"{file}: need a header and at least two rows of t,value")
    return tuple(data[:, 0].tolist()), tuple(data[:, 1].tolist())


def _series(table, folder, where):
    table = dict(table)
    if "file" in table:
        t, v = read_series(folder / table.pop("file"))
    elif table.pop("source", None) == "csu-stride":  # the embedded CSU stride's knee flexion (rad)
        from jaxmbd import datasets

        t, v = (tuple(np.asarray(a, float).tolist()) for a in datasets.stride_knee_flexion(datasets.load_default()))
    else:
        raise ModelError(f"{where}: give `file` (CSV t,value) or source = \"csu-stride\"")
    return table, t, v


def read_config(path):
    """The config file as a dict (TOML errors as ModelError)."""
    with open(path, "rb") as f:
        try:
            return tomllib.load(f)
        except tomllib.TOMLDecodeError as e:
            raise ModelError(f"{path}: {e}") from None


def load_config(path):
    """(model, design, values, analysis, metrics, chunk) from a sweep config file."""
    path = pathlib.Path(path)
    config = read_config(path)
    folder = path.parent
    if "model" not in config or not config.get("design"):
        raise ModelError(f"{path}: a sweep config needs `model` and at least one [[design]] table")
    model = add_forces(_model(config["model"], folder), config.get("force", ()), f"{path}: [[force]]")
    design = Design([_make(Variable, d, path, "[[design]]") for d in config["design"]])
    sampler = dict(config.get("sampler", {"kind": "grid"}))
    kind = sampler.pop("kind", "grid")
    if "file" in sampler:
        sampler["file"] = folder / sampler["file"]
    values = design.sample(kind, **sampler)
    analysis = dict(config.get("analysis", {}))
    if "motion" in analysis:
        rest, t, v = _series(analysis["motion"], folder, f"{path}: [analysis.motion]")
        analysis["motion"] = _make(Motion, {**rest, "t": t, "value": v}, path, "[analysis.motion]")
    analysis = _make(Analysis, analysis, path, "[analysis]")
    metrics = dict(config.get("metrics", {}))
    tracking = []
    for tr in metrics.pop("tracking", ()):
        rest, t, v = _series(tr, folder, f"{path}: [[metrics.tracking]]")
        tracking.append(_make(Tracking, {**rest, "t": t, "value": v}, path, "[[metrics.tracking]]"))
    metrics = _make(Metrics, {**metrics, "tracking": tracking}, path, "[metrics]")
    return model, design, values, analysis, metrics, int(config.get("chunk", 64))


def run(args):
    from .design_opt import optimize_from_config
    from .sweep_plots import plot_sweep

    config = read_config(args.config)
    loaded = load_config(args.config)
    model, design, values, analysis, metrics, chunk = loaded
    out = pathlib.Path(args.out)
    progress = not getattr(args, "no_progress", False)
    if not getattr(args, "plots_only", False):
        table = sweep(model, design, values, analysis, metrics, out=out, chunk=chunk, resume=args.resume, progress=progress)
        failed = int(sum(table["status"] != 0)) if table else 0
        print(f"wrote {out / 'sweep.csv'}: {len(values)} designs, {failed} failed")
        if "optimize" in config:
            optimize_from_config(loaded, config["optimize"], out, progress=progress)
            print(f"wrote {out / 'optimized.csv'}")
    if "plots" in config or getattr(args, "plots_only", False):
        for file in plot_sweep(out, args.config):
            print(f"wrote {file}")
