"""Sweep configuration files: `load_config(path)` reads a TOML sweep config into the model, the
design, its sampled values, the analysis, the metrics and the chunk size that `run.sweep`
takes; `model_files.read_config(path)` gives the raw dict (whose `[plots]` and `[optimize]` tables the
command line hands to `plots.plot_sweep` and `optimize.optimize_from_config`).

Config keys (see docs/sweeps.md): `model` (zoo name or model file, relative paths from the
config's folder), `chunk` (designs per vmapped call, default 64), `[[force]]` (force elements
added to the model: `type` a `ModelBuilder` method "spring_damper" | "rotational_spring_damper"
and its arguments), `[analysis]` (type "kinematics" | "simulate" | "inverse_dynamics", t1, dt,
t0, integrator, max_violation, min_margin, max_jump; `[analysis.motion]` body, file or source =
"csu-stride", scale, offset), `[[design]]` (path, min, max, n for the grid, name, unit),
`[sampler]` (kind "grid" | "random" | "lhs" | "table", n, seed, file), `[metrics]` (coordinate,
drivers, joints, power, singularity; `[[metrics.tracking]]` coordinate, file, name), `[plots]`
(see `plots`) and `[optimize]` (see `optimize`).

This module reads the file into the spec objects (`design`, `analysis`, `metrics`); only the
command line (`cli`) imports it, so the plots and the design optimisation take what it read.
"""

import pathlib

import numpy as np

from jaxmbd import ConfigurationError, ModelError

from ..model_files import add_forces, model_from_spec, read_config

from .analysis import Analysis, Motion
from .design import Design, Variable
from .metrics import Metrics, Tracking


def _make(cls, table, path, where):
    try:
        return cls(**table)
    except TypeError as e:
        raise ConfigurationError(f"{path}: {where}: {e}") from None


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
        import jaxmbd.datasets as datasets

        t, v = (tuple(np.asarray(a, float).tolist()) for a in datasets.stride_knee_flexion(datasets.load_default()))
    else:
        raise ConfigurationError(f"{where}: give `file` (CSV t,value) or source = \"csu-stride\"")
    return table, t, v


def load_config(path):
    """(model, design, values, analysis, metrics, chunk) from a sweep config file."""
    path = pathlib.Path(path)
    config = read_config(path)
    folder = path.parent
    if "model" not in config or not config.get("design"):
        raise ConfigurationError(f"{path}: a sweep config needs `model` and at least one [[design]] table")
    model = add_forces(model_from_spec(config["model"], folder), config.get("force", ()), f"{path}: [[force]]")
    design = Design(tuple(_make(Variable, d, path, "[[design]]") for d in config["design"]))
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
