"""`jaxmbd sweep CONFIG.toml --out DIR [--resume] [--plots-only]`: a design sweep from a TOML config.

The config's keys are listed in `config` (and docs/sweeps.md). Writes DIR/sweep.csv,
DIR/units.json, DIR/sweep_meta.json (the configuration's fingerprint), the plots and
DIR/optimized.csv. A DIR holding a sweep of another configuration is refused, with or without
--resume (see `store`). The glue between the file and the library: it reads the config
(`config`) and hands its parts to `run.sweep`, `plots.plot_sweep` and `optimize.optimize_from_config`.
"""

import pathlib

from ..model_files import read_config
from .config import load_config
from .run import sweep
from .table import CSV_NAME

DEFAULT_OUT = "sweep-output"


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


def run(args):
    from .optimize import OPTIMIZED_NAME, optimize_from_config  # optax and matplotlib only when a sweep runs
    from .plots import plot_sweep

    from jaxmbd.biomech.cli import use_compilation_cache

    config = read_config(args.config)
    loaded = load_config(args.config)
    use_compilation_cache()  # a later sweep of the same structure loads its compiled programs
    model, design, values, analysis, metrics, chunk = loaded
    out = pathlib.Path(args.out)
    progress = not getattr(args, "no_progress", False)
    if not getattr(args, "plots_only", False):
        table = sweep(model, design, values, analysis, metrics, out=out, chunk=chunk, resume=args.resume, progress=progress)
        failed = int(sum(table["status"] != 0)) if table else 0
        print(f"wrote {out / CSV_NAME}: {len(values)} designs, {failed} failed")
        if "optimize" in config:
            optimize_from_config(loaded, config["optimize"], out, progress=progress)
            print(f"wrote {out / OPTIMIZED_NAME}")
    if "plots" in config or getattr(args, "plots_only", False):
        for file in plot_sweep(out, config, loaded):
            print(f"wrote {file}")
