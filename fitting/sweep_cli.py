"""`jaxmbd sweep CONFIG.toml --out DIR [--resume]`: a design sweep from a TOML config.

Config keys (see docs/sweeps.md): `model` (zoo name or model file, relative paths from the
config's folder), `chunk` (designs per vmapped call, default 64), `[analysis]` (type
"kinematics" | "simulate", t1, dt, t0, integrator, max_violation), `[[design]]` (path, min, max,
n for the grid, name, unit), `[sampler]` (kind "grid" | "random" | "lhs" | "table", n, seed,
file) and `[metrics]` (coordinate "body.x|y|phi", drivers, joints, singularity). Writes
DIR/sweep.csv and DIR/units.json.
"""

import pathlib
import tomllib

from jaxmbd import ModelError
from jaxmbd.io import load_model
from jaxmbd.io.toml_model import zoo_names, zoo_path

from .sweep import Analysis, Design, Metrics, Variable, sweep

DEFAULT_OUT = "sweep-output"


def add_parser(commands):
    parser = commands.add_parser(
        "sweep", help="run one analysis on many designs of a model (vmapped, sharded, resumable)",
        description="Batched design sweep from a TOML config: one CSV row of metrics and status per design.",
    )
    parser.add_argument("config", metavar="CONFIG.toml", help="sweep configuration (see docs/sweeps.md)")
    parser.add_argument("--out", default=DEFAULT_OUT, metavar="DIR", help=f"output folder (default ./{DEFAULT_OUT})")
    parser.add_argument("--resume", action="store_true", help="keep the rows already in DIR/sweep.csv, run the rest")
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


def _make(cls, table, path, where):
    try:
        return cls(**table)
    except TypeError as e:
        raise ModelError(f"{path}: {where}: {e}") from None


def load_config(path):
    """(model, design, values, analysis, metrics, chunk) from a sweep config file."""
    path = pathlib.Path(path)
    with open(path, "rb") as f:
        try:
            config = tomllib.load(f)
        except tomllib.TOMLDecodeError as e:
            raise ModelError(f"{path}: {e}") from None
    folder = path.parent
    if "model" not in config or not config.get("design"):
        raise ModelError(f"{path}: a sweep config needs `model` and at least one [[design]] table")
    model = _model(config["model"], folder)
    design = Design([_make(Variable, d, path, "[[design]]") for d in config["design"]])
    sampler = dict(config.get("sampler", {"kind": "grid"}))
    kind = sampler.pop("kind", "grid")
    if "file" in sampler:
        sampler["file"] = folder / sampler["file"]
    values = design.sample(kind, **sampler)
    analysis = _make(Analysis, config.get("analysis", {}), path, "[analysis]")
    metrics = _make(Metrics, config.get("metrics", {}), path, "[metrics]")
    return model, design, values, analysis, metrics, int(config.get("chunk", 64))


def run(args):
    model, design, values, analysis, metrics, chunk = load_config(args.config)
    table = sweep(model, design, values, analysis, metrics, out=args.out, chunk=chunk, resume=args.resume,
                  progress=not getattr(args, "no_progress", False))
    failed = int(sum(table["status"] != 0)) if table else 0
    print(f"wrote {pathlib.Path(args.out) / 'sweep.csv'}: {len(values)} designs, {failed} failed")
