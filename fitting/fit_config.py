"""Fit configuration files: `load_fit_config(path)` reads a TOML fit config into a `FitConfig`
(model, free parameters, measured inputs and targets in SI units, windows, optimiser), checking
every key before anything is compiled.

Config keys (see docs/fitting.md, "A fit from a file"): `model` (zoo name or model file, relative
paths from the config's folder; `.osim` files are refused, see `_fit_model`), `[[force]]` (as in
a sweep config), `[analysis]`, `[[input]]`, `[[target]]`, `[[parameter]]`, `[loss]`,
`[optimizer]` and `[windows]` (their keys are the `*_KEYS` tuples below). Every error is a
`ConfigurationError` naming the file, the table and the key.

A measured quantity (an input or a target) is one of: `coordinate = "body.x|y|phi"`,
`angle = ["a", "b"]` (phi_a - phi_b, rad, the engine's relative angle) or
`point = {body = "b", at = [x, y], axis = "x|y"}` (global x or y, m, of a body point given in
the body frame from its centre of mass). Its `file` is a CSV with one header line, an OpenSim
.mot/.sto, or "embedded:csu" (`EMBEDDED_CSU`).
"""

import dataclasses
import functools
import math
import pathlib
from typing import NoReturn

import numpy as np

from jaxmbd import Checks, ConfigurationError, Model, ModelBuilder, ModelError, Spline, solver_named

from .params import TRANSFORMS, Parameter, ParameterSet
from .model_files import add_forces, model_from_spec, read_config

ANALYSES = ("simulate", "kinematics")
INITIAL_STATES = ("fitted", "measured", "model")
METHODS = ("lm", "adam", "lbfgs")
AXES = {"x": 0, "y": 1, "phi": 2}
#: unit name: (quantity, factor to SI). Targets and inputs are converted to SI with the factor;
#: RMSE figures are reported back in the config's unit.
UNITS = {
    "rad": ("angle", 1.0), "deg": ("angle", math.pi / 180.0),
    "m": ("length", 1.0), "cm": ("length", 0.01), "mm": ("length", 0.001),
    "N": ("force", 1.0), "N m": ("moment", 1.0),
}  # fmt: skip
TOP_KEYS = ("model", "force", "analysis", "input", "target", "parameter", "loss", "optimizer", "windows")
ANALYSIS_KEYS = ("type", "dt", "integrator", "initial", "initial_span", "max_violation", "energy_tolerance")
SIGNAL_KEYS = ("name", "file", "column", "time", "unit", "coordinate", "angle", "point")
TARGET_KEYS = (*SIGNAL_KEYS, "weight", "window")
PARAMETER_KEYS = ("path", "transform", "initial", "unit", "prior", "name")
LOSS_KEYS = ("prior_weight", "weights")
OPTIMIZER_KEYS = ("method", "max_iter", "learning_rate", "tol")
WINDOW_KEYS = ("train", "heldout")
POINT_KEYS = ("body", "at", "axis")
#: `file` of the embedded Cleveland State trial's right leg: columns `time` (s), `hip_x`, `hip_y`
#: (m, the RGTRO marker), `thigh_angle_deg`, `shank_angle_deg`, `foot_angle_deg` (deg, the marker
#: lines RGTRO -> RLEK, RLEK -> RLM, RHEE -> RMT5), `knee_flexion_deg` (thigh - shank) and
#: `ankle_angle_deg` (foot - shank); markers filtered at 6 Hz as `jaxmbd.biomech.csu_leg` does.
EMBEDDED_CSU = "embedded:csu"


@dataclasses.dataclass(frozen=True)
class Quantity:
    """What a signal measures: `kind` "coordinate" (body row `body`, `axis` 0|1|2), "angle"
    (phi of body row `body` minus phi of row `other`) or "point" (global `axis` 0|1 of the point
    `at` (2,) m of body row `body`); `unit` the quantity's kind ("angle" or "length")."""

    kind: str
    body: int
    axis: int = 2
    other: int = -1
    at: tuple = (0.0, 0.0)

    @property
    def unit(self) -> str:
        return "angle" if self.kind == "angle" or (self.kind == "coordinate" and self.axis == 2) else "length"


@dataclasses.dataclass(frozen=True)
class Signal:
    """A measured signal: `name`, `time` (n,) s, `value` (n,) SI, the config's `unit` and its
    factor to SI, the `quantity` it measures, `weight` and the `window` (t0, t1) s it is
    compared in (the whole record by default)."""

    name: str
    time: np.ndarray
    value: np.ndarray
    unit: str
    factor: float
    quantity: Quantity
    weight: float = 1.0
    window: tuple = (-math.inf, math.inf)


@dataclasses.dataclass(frozen=True)
class FitConfig:
    """A fit read from a config file: the `model` with the inputs as drivers, the `params`
    (`ParameterSet` with the prior weight), `analysis` "simulate" | "kinematics", `dt` s,
    `integrator` (a `jaxmbd.SOLVERS` name), `initial` "measured" | "model", `initial_span` s
    (samples used for the measured initial value and rate), `max_violation` and
    `energy_tolerance` (the run's `jaxmbd.Checks`), the `targets`
    (`Signal`s), the `train` and `heldout` windows ((t0, t1) s each), `method`, `max_iter`,
    `learning_rate`, `tol`, and the parsed `config` dict with its `path`."""

    path: pathlib.Path
    config: dict
    model: Model
    params: ParameterSet
    analysis: str
    dt: float
    integrator: str
    initial: str
    initial_span: float
    max_violation: float
    energy_tolerance: float
    targets: tuple
    train: tuple
    heldout: tuple
    method: str
    max_iter: int
    learning_rate: float
    tol: float


def _refuse(path, where, message) -> NoReturn:
    raise ConfigurationError(f"{path}: {where}: {message}")


def _check_keys(path, where, table, allowed):
    if not isinstance(table, dict):
        _refuse(path, where, f"must be a table, got {table!r}")
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        _refuse(path, where, f"unknown key `{unknown[0]}`; {where} takes {list(allowed)}")


def _number(path, where, key, value, positive=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or (positive and value <= 0):
        _refuse(path, where, f"key `{key}` must be a {'positive ' if positive else ''}finite number, got {value!r}")
    return float(value)


def _windows(path, where, key, value):
    """((t0, t1), ...) from [[t0, t1], ...] with t0 < t1."""
    ok = isinstance(value, list) and all(isinstance(w, list) and len(w) == 2 for w in value)
    if ok:
        windows = tuple((_number(path, where, key, w[0]), _number(path, where, key, w[1])) for w in value)
        if all(a < b for a, b in windows):
            return windows
    _refuse(path, where, f"key `{key}` must be a list of [t0, t1] windows with t0 < t1 (s), got {value!r}")


def _fit_model(path, spec):
    """The model named by `model`: a model file or zoo name (as in a sweep config)."""
    if not isinstance(spec, str):
        _refuse(path, "model", f"must be a model file or zoo name, got {spec!r}")
    if spec.lower().endswith(".osim"):
        _refuse(path, "model", f"{spec}: an OpenSim model is not a free mechanism: its sagittal model "
                "(jaxmbd.biomech.SagittalModel) drives every joint from the trial's coordinates, so it has nothing to "
                "simulate; fit OpenSim trials with `jaxmbd fit --problem residual`, or write the mechanism as a model file")  # fmt: skip
    try:
        return model_from_spec(spec, path.parent)
    except (ConfigurationError, ModelError, OSError) as e:
        _refuse(path, "model", str(e))


def _body(path, where, key, model, name):
    if name not in model.body_names:
        _refuse(path, where, f"key `{key}`: no body named {name!r}; bodies are {list(model.body_names)}")
    return model.body_names.index(name)


def _quantity(path, where, table, model) -> Quantity:
    given = [k for k in ("coordinate", "angle", "point") if k in table]
    if len(given) != 1:
        _refuse(path, where, "give exactly one of `coordinate` (\"body.x|y|phi\"), `angle` ([body_a, body_b]) or `point` "
                f"({{body, at, axis}}), got {given or 'none'}")  # fmt: skip
    key = given[0]
    value = table[key]
    if key == "coordinate":
        body, _, axis = str(value).rpartition(".")
        if axis not in AXES:
            _refuse(path, where, f"key `coordinate` must be \"body.x|y|phi\", got {value!r}")
        return Quantity("coordinate", _body(path, where, key, model, body), AXES[axis])
    if key == "angle":
        if not (isinstance(value, list) and len(value) == 2):
            _refuse(path, where, f"key `angle` must be [body_a, body_b] (phi_a - phi_b), got {value!r}")
        return Quantity("angle", _body(path, where, key, model, value[0]), other=_body(path, where, key, model, value[1]))
    _check_keys(path, f"{where} point", value, POINT_KEYS)
    at = value.get("at", [0.0, 0.0])
    if not (isinstance(at, list) and len(at) == 2):
        _refuse(path, where, f"key `point.at` must be [x, y] (m, body frame), got {at!r}")
    if value.get("axis") not in ("x", "y"):
        _refuse(path, where, f"key `point.axis` must be \"x\" or \"y\", got {value.get('axis')!r}")
    at = tuple(_number(path, where, "point.at", a) for a in at)
    return Quantity("point", _body(path, where, "point.body", model, value.get("body")), AXES[value["axis"]], at=at)


def _read_columns(path, where, file):
    """(time column name or None, {column: (n,) values as in the file}, whether its angles are
    in degrees: None unless a .mot/.sto header says) of a CSV or an OpenSim .mot/.sto (its time
    column is `time`)."""
    if file == EMBEDDED_CSU:
        return "time", _embedded_csu(), None
    source = path.parent / file if not pathlib.Path(file).is_absolute() else pathlib.Path(file)
    if not source.is_file():
        _refuse(path, where, f"key `file`: {source}: no such file")
    if source.suffix.lower() in (".mot", ".sto"):
        from jaxmbd.datasets import read_storage

        storage = read_storage(source)
        columns = {"time": np.asarray(storage.time), **{c: np.asarray(storage.column(c)) for c in storage.columns}}
        return "time", columns, storage.in_degrees
    with open(source) as f:
        header = [h.strip() for h in f.readline().strip().split(",")]
    try:
        data = np.loadtxt(source, delimiter=",", skiprows=1, ndmin=2)
    except ValueError as e:
        _refuse(path, where, f"key `file`: {source}: not a CSV of numbers under one header line ({e})")
    if data.shape[1] != len(header) or len(data) < 2:
        _refuse(path, where, f"key `file`: {source}: need a header of {data.shape[1]} names and at least two rows")
    return None, {h: data[:, k] for k, h in enumerate(header)}, None


@functools.cache
def _embedded_csu() -> dict:
    """The columns `EMBEDDED_CSU` names: the embedded Cleveland State trial's right leg filtered
    as `jaxmbd.biomech.csu_leg.leg_kinematics` filters it (6 Hz); read once, read-only arrays."""
    from jaxmbd.biomech.csu_leg import leg_kinematics
    from jaxmbd.datasets import load_default

    kin = leg_kinematics(load_default())
    hip = kin.marker("RGTRO")
    angles = {f"{seg}_angle_deg": kin.angle[seg] for seg in ("thigh", "shank", "foot")}
    angles.update(knee_flexion_deg=kin.angle["thigh"] - kin.angle["shank"], ankle_angle_deg=kin.angle["foot"] - kin.angle["shank"])
    columns = {"time": kin.time, "hip_x": hip[:, 0], "hip_y": hip[:, 1], **{k: np.degrees(v) for k, v in angles.items()}}
    for v in columns.values():
        v.flags.writeable = False
    return columns


def _signal(path, where, table, model, keys) -> Signal:
    _check_keys(path, where, table, keys)
    for key in ("file", "column", "unit"):
        if key not in table:
            _refuse(path, where, f"key `{key}` is missing")
    unit = table["unit"]
    if unit not in UNITS:
        _refuse(path, where, f"key `unit`: unknown unit {unit!r}; use one of {list(UNITS)}")
    quantity = _quantity(path, where, table, model)
    if UNITS[unit][0] != quantity.unit:
        _refuse(path, where, f"key `unit`: {unit!r} is not a unit of {quantity.unit}; use one of "
                f"{[u for u, (q, _) in UNITS.items() if q == quantity.unit]}")  # fmt: skip
    default_time, columns, in_degrees = _read_columns(path, where, table["file"])
    if in_degrees is not None and quantity.unit == "angle" and unit != ("deg" if in_degrees else "rad"):
        _refuse(path, where, f"key `unit`: {table['file']} says inDegrees={'yes' if in_degrees else 'no'}, so its angles are in "
                f"{'deg' if in_degrees else 'rad'}, not {unit}")  # fmt: skip
    time_key = table.get("time", default_time or next(iter(columns)))
    for key, column in (("time", time_key), ("column", table["column"])):
        if column not in columns:
            _refuse(path, where, f"key `{key}`: no column {column!r} in {table['file']}; columns are {list(columns)}")
    time, value = columns[time_key], columns[table["column"]]
    if not (np.all(np.isfinite(time)) and np.all(np.diff(time) > 0)):
        _refuse(path, where, f"key `time`: column {time_key!r} of {table['file']} must be finite and increasing")
    if not np.all(np.isfinite(value)):
        _refuse(path, where, f"key `column`: column {table['column']!r} of {table['file']} has non-finite values")
    factor = UNITS[unit][1]
    name = str(table.get("name", table["column"]))
    weight = _number(path, where, "weight", table.get("weight", 1.0), positive=True)
    window = (-math.inf, math.inf)
    if "window" in table:
        window = _windows(path, where, "window", [table["window"]])[0]
    return Signal(name, np.asarray(time, float), factor * np.asarray(value, float), unit, factor, quantity, weight, window)


def driven(model: Model, quantity: Quantity, function, name: str) -> Model:
    """`model` with one more driver: `quantity` = function(t) (SI)."""
    helper = ModelBuilder()
    for body in model.body_names:
        helper.body(body, 1.0, 1.0, (0.0, 0.0, 0.0))
    names = model.body_names
    if quantity.kind == "angle":
        helper.relative_angle_driver((names[quantity.body], names[quantity.other]), function, name=name)
    elif quantity.kind == "coordinate" and quantity.axis == 2:
        helper.angle_driver(names[quantity.body], function, name=name)
    else:
        helper.coordinate_driver(names[quantity.body], "xy"[quantity.axis], function, point=quantity.at, name=name)
    return model.replace(drivers=tuple(model.drivers) + tuple(helper.build().drivers))


def _parameters(path, config, model, prior_weight):
    tables = config.get("parameter", [])
    if not isinstance(tables, list) or not tables:
        _refuse(path, "[[parameter]]", "give at least one [[parameter]] table (path, transform, initial, unit, prior)")
    params = []
    for i, table in enumerate(tables):
        where = f"[[parameter]] {i + 1}"
        _check_keys(path, where, table, PARAMETER_KEYS)
        if "path" not in table:
            _refuse(path, where, "key `path` is missing")
        transform = table.get("transform", "identity")
        transform = tuple(transform) if isinstance(transform, list) else transform
        prior = table.get("prior")
        if prior is not None and not (isinstance(prior, list) and len(prior) == 2 and _number(path, where, "prior", prior[1], positive=True)):
            _refuse(path, where, f"key `prior` must be [mean, sd] with sd > 0, got {prior!r}")
        parameter = Parameter(table["path"], transform, table.get("initial"), str(table.get("unit", "")),
                              None if prior is None else (float(prior[0]), float(prior[1])), table.get("name"))  # fmt: skip
        kind = transform[0] if isinstance(transform, tuple) else transform
        box = kind == "box" and len(transform) == 3 and all(isinstance(v, (int, float)) for v in transform[1:])
        if kind not in TRANSFORMS or (kind == "box") != box:
            _refuse(path, where, f"key `transform` must be one of {TRANSFORMS[:-1]} or [\"box\", lo, hi], got {table.get('transform')!r}")
        for key, trial in (("path", Parameter(parameter.path)), ("initial", parameter)):
            try:
                ParameterSet(model, [trial])
            except (ConfigurationError, ModelError) as e:
                _refuse(path, where, f"key `{key}`: {e}")
        params.append(parameter)
    try:
        return ParameterSet(model, params, prior_weight=prior_weight)
    except ModelError as e:
        _refuse(path, "[[parameter]]", str(e))


def load_fit_config(path) -> FitConfig:
    """The fit in the TOML file `path`; **Raises:** `ConfigurationError` naming the file, table and key."""
    path = pathlib.Path(path)
    config = read_config(path)
    _check_keys(path, "top level", config, TOP_KEYS)
    if "model" not in config:
        _refuse(path, "top level", "key `model` is missing (a model file or zoo name)")
    model = _fit_model(path, config["model"])
    try:
        model = add_forces(model, config.get("force", ()), f"{path}: [[force]]")
    except ModelError as e:
        _refuse(path, "[[force]]", str(e))
    analysis = config.get("analysis", {})
    _check_keys(path, "[analysis]", analysis, ANALYSIS_KEYS)
    kind = analysis.get("type", "simulate")
    if kind not in ANALYSES:
        _refuse(path, "[analysis]", f"key `type` must be one of {ANALYSES}, got {kind!r}")
    integrator = analysis.get("integrator", "rk4")
    try:
        solver_named(integrator)
    except ValueError as e:
        _refuse(path, "[analysis]", f"key `integrator`: {e}")
    initial = analysis.get("initial", "fitted")
    if initial not in INITIAL_STATES:
        _refuse(path, "[analysis]", f"key `initial` must be one of {INITIAL_STATES}, got {initial!r}")
    dt = _number(path, "[analysis]", "dt", analysis.get("dt", 0.01), positive=True)
    span = _number(path, "[analysis]", "initial_span", analysis.get("initial_span", 0.2), positive=True)
    violation = _number(path, "[analysis]", "max_violation", analysis.get("max_violation", 1e-3), positive=True)
    energy = _number(path, "[analysis]", "energy_tolerance", analysis.get("energy_tolerance", Checks().energy_tolerance), positive=True)
    for i, table in enumerate(config.get("input", [])):
        signal = _signal(path, f"[[input]] {i + 1}", table, model, SIGNAL_KEYS)
        try:
            model = driven(model, signal.quantity, Spline(signal.time, signal.value), f"input_{signal.name}")
        except ModelError as e:
            _refuse(path, f"[[input]] {i + 1}", str(e))
    if not config.get("target"):
        _refuse(path, "[[target]]", "give at least one [[target]] table (the measured signals fitted)")
    targets = tuple(_signal(path, f"[[target]] {i + 1}", t, model, TARGET_KEYS) for i, t in enumerate(config["target"]))
    names = [t.name for t in targets]
    if len(set(names)) != len(names):
        _refuse(path, "[[target]]", f"target names must differ (key `name`), got {names}")
    loss = config.get("loss", {})
    _check_keys(path, "[loss]", loss, LOSS_KEYS)
    weights = loss.get("weights", {})
    _check_keys(path, "[loss] weights", weights, names)
    targets = tuple(dataclasses.replace(t, weight=t.weight * _number(path, "[loss] weights", t.name, weights.get(t.name, 1.0), positive=True))
                    for t in targets)  # fmt: skip
    prior_weight = _number(path, "[loss]", "prior_weight", loss.get("prior_weight", 1.0))
    if prior_weight < 0:
        _refuse(path, "[loss]", f"key `prior_weight` must be >= 0, got {prior_weight!r}")
    params = _parameters(path, config, model, prior_weight)
    optimizer = config.get("optimizer", {})
    _check_keys(path, "[optimizer]", optimizer, OPTIMIZER_KEYS)
    method = optimizer.get("method", "lm")
    if method not in METHODS:
        _refuse(path, "[optimizer]", f"key `method` must be one of {METHODS}, got {method!r}")
    max_iter = optimizer.get("max_iter", 60)
    if isinstance(max_iter, bool) or not isinstance(max_iter, int) or max_iter < 1:
        _refuse(path, "[optimizer]", f"key `max_iter` must be a positive integer, got {max_iter!r}")
    windows = config.get("windows", {})
    _check_keys(path, "[windows]", windows, WINDOW_KEYS)
    span_all = (max(t.time[0] for t in targets), min(t.time[-1] for t in targets))
    train = _windows(path, "[windows]", "train", windows["train"]) if "train" in windows else (span_all,)
    heldout = _windows(path, "[windows]", "heldout", windows["heldout"]) if "heldout" in windows else ()
    for key, group in (("train", train), ("heldout", heldout)):
        for w in group:
            for t in targets:
                if w[0] < t.time[0] or w[1] > t.time[-1]:
                    _refuse(path, "[windows]", f"key `{key}`: window {list(w)} s is not inside the samples of target {t.name!r} "
                            f"({t.time[0]:g}-{t.time[-1]:g} s)")  # fmt: skip
    return FitConfig(path, config, model, params, kind, dt, integrator, initial, span, violation, energy, targets, train, heldout,
                     method, max_iter, _number(path, "[optimizer]", "learning_rate", optimizer.get("learning_rate", 1e-2), positive=True),
                     _number(path, "[optimizer]", "tol", optimizer.get("tol", 1e-10), positive=True))  # fmt: skip
