"""Inverse dynamics of an OpenSim trial on the sagittal model of any OpenSim model, the way
OpenSim's InverseDynamicsTool processes the same files.

Coordinates: read with one unit rule (`jaxmbd.datasets.read_coordinates`), filtered as OpenSim
filters them (`opensim_coordinate_filter`: padding and its 3rd-order zero-lag IIR; no filter for
a negative cut-off), splined by the interpolating natural quintic spline OpenSim uses and
differentiated from it. External loads: `external_loads.applied_loads`. The motion of every
planar body follows from the model's exact forward kinematics (`SagittalModel.states`), the
engine's inverse dynamics (`jaxmbd.inverse_dynamics`) gives the driver reactions, and the
virtual work of those gives each in-plane coordinate's generalized force, named as OpenSim
names it (`<coordinate>_moment` for rotational coordinates, `<coordinate>_force` otherwise).
Model forces (muscles, ligaments, limit forces) are not part of the planar model: the result
equals OpenSim's with all of them excluded, and the report says which the model has.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import pathlib
import time as _time
import warnings
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from jaxmbd import Model, PiecewiseLinear, Spline
from jaxmbd.datasets import (
    InverseDynamicsSetup,
    OsimModel,
    TrialCoordinates,
    gait_events,
    natural_spline,
    opensim_coordinate_filter,
    read_coordinates,
    read_external_loads_file,
    read_inverse_dynamics_setup,
    read_osim,
    read_storage,
    write_storage,
)
from jaxmbd.datasets.errors import DataWarning
from jaxmbd.datasets.osim import ROTATIONAL
from jaxmbd.files import open_atomic

from . import checks
from .batched import SMALLEST_LENGTH, bucket, driver_reactions, pad_knots, pad_rows, pad_samples, unpad_functions, with_samples
from .external_loads import STANCE_FORCE, applied_loads, loads_by_nearest_body
from .sagittal import PlanarStates, SagittalModel

if TYPE_CHECKING:
    from scipy.interpolate import BSpline

#: Coordinate cut-off (Hz) when neither the caller nor a setup file gives one.
DEFAULT_CUTOFF = 6.0
#: Out-of-plane coordinates that move more than this (deg) in the analysed window are reported.
OUT_OF_PLANE_MOTION_DEG = 5.0
#: Some thing must be massive for the engine; massless OpenSim bodies get this mass (kg) and
#: inertia (kg m^2), which changes the moments by less than 1e-7 N m.
MASSLESS = 1e-9

#: A file path.
StrPath = str | os.PathLike[str]


class AnalysisWarning(UserWarning):
    """Something in a gait analysis a user should check; also listed in the report."""


@dataclasses.dataclass
class InverseDynamicsResult:
    """Generalized forces of an OpenSim trial.

    `time` (n,) s; `columns` OpenSim's names (`hip_flexion_r_moment` N m, `pelvis_tx_force` N),
    `values` (n, ncol) in those units and OpenSim's signs; `warnings` what to check; `report`
    everything the run used and found (JSON-ready); `sagittal` the `SagittalModel`; `model` the
    driven engine model; `states` the planar motion; `loads` the applied `PlanarLoad`s.
    """

    time: np.ndarray
    columns: tuple[str, ...]
    values: np.ndarray
    warnings: list[str]
    report: dict
    sagittal: SagittalModel
    model: object
    states: object
    loads: list

    def column(self, name: str) -> np.ndarray:
        try:
            return self.values[:, self.columns.index(name)]
        except ValueError:
            raise KeyError(f"no column {name!r}; columns are {list(self.columns)}") from None

    def write(self, folder: str | os.PathLike[str], stem: str = "inverse_dynamics") -> list[str]:
        """`stem`.sto (OpenSim storage) and `stem`.csv (units in the column names) in `folder`."""
        folder = pathlib.Path(folder)
        checks.check_finite_output(folder / f"{stem}.sto", self.columns, np.column_stack([self.time, self.values])[:, 1:])
        folder.mkdir(parents=True, exist_ok=True)
        write_storage(folder / f"{stem}.sto", self.time, self.columns, self.values, title="Inverse Dynamics Generalized Forces")
        units = [f"{c}_N" if c.endswith("_force") else f"{c}_Nm" for c in self.columns]
        with open_atomic(folder / f"{stem}.csv") as fh:
            np.savetxt(fh, np.column_stack([self.time, self.values]), delimiter=",",
                       header=",".join(["time_s", *units]), comments="", fmt="%.10g")  # fmt: skip
        return [f"{stem}.sto", f"{stem}.csv"]

    def compare(self, reference: str | os.PathLike[str]) -> dict:
        """Pearson r, RMS difference (N m or N) and RMS as a fraction of the reference's peak per
        column shared with a reference storage (OpenSim's ID result), at its nearest times."""
        ref = read_storage(reference)
        lacking = [c for c in self.columns if c not in ref.columns]
        if lacking:
            warnings.warn(DataWarning(ref.source, None, lacking[0], f"the reference lacks {len(lacking)} result column(s) "
                                      f"({', '.join(lacking[:4])}); they are not compared"), stacklevel=2)  # fmt: skip
        rows = np.asarray([int(np.argmin(np.abs(np.asarray(ref.time) - t))) for t in self.time])
        out = {}
        for k, col in enumerate(self.columns):
            if col not in ref.columns:
                continue
            r, ours = np.asarray(ref.column(col))[rows], self.values[:, k]
            rms = float(np.sqrt(np.mean((ours - r) ** 2)))
            peak = float(np.max(np.abs(r)))
            corr = float(np.corrcoef(ours, r)[0, 1]) if np.std(r) > 0 and np.std(ours) > 0 else float("nan")
            out[col] = {"r": corr, "rms": rms, "rms_rel": rms / peak if peak > 0 else float("nan")}
        return out


def _find_index(time, value) -> int:
    """OpenSim's Storage::findIndex: the last sample at or before `value` (0 before the start)."""
    return max(int(np.searchsorted(time, value + 1e-9, side="right")) - 1, 0)


def _existing(path, what: str) -> str:
    if path is None:
        raise ValueError(f"inverse dynamics: no {what} given")
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{what} {path}: no such file")
    return os.fspath(path)


def opensim_inverse_dynamics(model: StrPath | None = None, coordinates: StrPath | None = None, *, external_loads: StrPath | None = None,
                             grf: StrPath | None = None, setup: StrPath | None = None, t0: float | None = None, t1: float | None = None,
                             cutoff: float | None = None, in_degrees: bool | None = None, mass: float | None = None) -> InverseDynamicsResult:  # fmt: skip
    """Net joint moments of an OpenSim trial (see the module docstring).

    **Arguments:** `model` (.osim of any generation), `coordinates` (IK .mot or states .sto),
    `external_loads` (ExternalLoads .xml; its datafile unless `grf` is given), `grf` (a ground
    reaction file; without an xml its force groups go to the bodies nearest their centres of
    pressure), `setup` (an InverseDynamicsTool setup .xml: the files, time range, cut-off and
    angle unit; the other arguments override it), `t0`, `t1` s (default: the whole file, or the
    setup's range), `cutoff` Hz (default: the setup's, else `DEFAULT_CUTOFF`; negative: no
    filter), `in_degrees` (True/False overrides what the files say), `mass` kg (for the
    plausibility checks; default the model's mass).

    **Returns:** `InverseDynamicsResult`. **Raises:** `DataFormatError` for files that cannot
    be read as OpenSim reads them, `FileNotFoundError`, `checks.PlausibilityError` for a result
    no human motion gives (it names the likely cause).
    """
    return opensim_inverse_dynamics_batch([dict(
        model=model, coordinates=coordinates, external_loads=external_loads, grf=grf, setup=setup, t0=t0, t1=t1,
        cutoff=cutoff, in_degrees=in_degrees, mass=mass,
    )])[0]  # fmt: skip


def opensim_inverse_dynamics_batch(trials: Sequence[StrPath | dict[str, Any]]) -> list[InverseDynamicsResult]:
    """`opensim_inverse_dynamics` of many trials (strides, subjects' sessions) at once: each
    trial is a setup path or a dict of that function's keyword arguments. Each model file is read
    once; trials whose sagittal models share a structure (the same model, the same kinds of
    loads) go through the engine in one vmapped call, compiled once per structure and length
    bucket (`batched.driver_reactions`), whatever their data.

    **Returns:** the `InverseDynamicsResult`s in the order of `trials`. **Raises:** as
    `opensim_inverse_dynamics`, for the first trial at fault; `TypeError` for a trial that is
    neither a path nor a dict.
    """
    models: dict = {}
    prepared = [_prepare(models, **_trial_arguments(trial)) for trial in trials]
    for sag in {id(p.sag): p.sag for p in prepared}.values():  # the motions of all trials of a model in one pass
        mine = [p for p in prepared if p.sag is sag]
        for p, (states, jacobian) in zip(mine, sag.states_of_trials([p.spline for p in mine], [p.ts for p in mine])):
            _build(p, states, jacobian)
    reactions, engine = driver_reactions([p.engine_model for p in prepared], [p.ts for p in prepared],
                                         [(p.states.q, p.states.qd, p.states.qdd) for p in prepared])  # fmt: skip
    return [_finish(p, r, e) for p, r, e in zip(prepared, reactions, engine)]


_TRIAL_KEYS = ("model", "coordinates", "external_loads", "grf", "setup", "t0", "t1", "cutoff", "in_degrees", "mass")


def _trial_arguments(trial) -> dict:
    if isinstance(trial, (str, os.PathLike)):
        return dict(setup=trial)
    if not isinstance(trial, dict):
        raise TypeError(f"a trial is a setup path or a dict of opensim_inverse_dynamics arguments, got {type(trial).__name__}")
    unknown = sorted(set(trial) - set(_TRIAL_KEYS))
    if unknown:
        raise TypeError(f"unknown trial argument(s) {unknown}; expected some of {list(_TRIAL_KEYS)}")
    return trial


@dataclasses.dataclass
class _Prepared:
    """A trial read, filtered and splined, its planar motion and loads found, its engine model built."""

    started: float
    notes: list
    setup: object
    spec: InverseDynamicsSetup | None
    model: str
    coordinates: str
    external_loads: object
    grf: object
    cutoff: float
    mass: float | None
    osim: OsimModel
    sag: SagittalModel
    coords: TrialCoordinates
    start: int
    stop: int
    ts: np.ndarray
    spline: BSpline
    # set by `_build`
    states: PlanarStates = dataclasses.field(init=False)
    jacobian: np.ndarray = dataclasses.field(init=False)
    loads: list = dataclasses.field(init=False)
    load_source: object = dataclasses.field(init=False)
    massless: list[str] = dataclasses.field(init=False)
    engine_model: Model = dataclasses.field(init=False)


def _read_model(models: dict, path: str):
    """(OsimModel, SagittalModel) of a model file, read once per batch (by path and mtime)."""
    key = (os.path.realpath(path), os.path.getmtime(path))
    if key not in models:
        osim = read_osim(path)
        models[key] = (osim, SagittalModel(osim))
    return models[key]


def _prepare(models: dict, model=None, coordinates=None, *, external_loads=None, grf=None, setup=None, t0=None, t1=None,
             cutoff=None, in_degrees=None, mass=None) -> _Prepared:  # fmt: skip
    """A trial read, its coordinates filtered and splined, its analysis times found (`_build` does the rest)."""
    started = _time.perf_counter()
    notes: list[str] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", DataWarning)
        spec = read_inverse_dynamics_setup(_existing(setup, "setup file")) if setup is not None else None
        model = _existing(model or (spec.model_file if spec else None), "model file")
        coordinates = _existing(coordinates or (spec.coordinates_file if spec else None), "coordinates file")
        external_loads = external_loads or (spec.external_loads_file if spec else None)
        if spec is not None:
            t0 = spec.time_range[0] if t0 is None else t0
            t1 = spec.time_range[1] if t1 is None else t1
            cutoff = spec.cutoff_hz if cutoff is None else cutoff
        cutoff = DEFAULT_CUTOFF if cutoff is None else float(cutoff)
        osim, sag = _read_model(models, model)
        coords = read_coordinates(read_storage(coordinates), osim, in_degrees=in_degrees, setup_in_degrees=spec.coordinates_in_degrees if spec else None)
    notes += [str(w.message) for w in caught]
    time = coords.time
    if time.size < 6:
        raise ValueError(f"{coordinates}: {time.size} samples; inverse dynamics needs at least 6")
    if cutoff >= 0:
        padded_t, filtered = opensim_coordinate_filter(time, coords.values, cutoff)
        spline = natural_spline(padded_t, filtered, 5)
    else:
        spline = natural_spline(time, coords.values, 5)
    start = _find_index(time, -math.inf if t0 is None else t0)
    stop = _find_index(time, math.inf if t1 is None else t1)
    ts = time[start : stop + 1]
    if ts.size < 2:
        raise ValueError(f"{coordinates}: the time range {t0}-{t1} s holds {ts.size} sample(s) of {time[0]:.4g}-{time[-1]:.4g} s")
    return _Prepared(started, notes, setup, spec, model, coordinates, external_loads, grf, cutoff, mass, osim, sag, coords,
                     start, stop, ts, spline)  # fmt: skip


@functools.cache
def _template(kind):
    return kind(np.zeros(2), np.zeros(2))


def _host_function(kind, t, values):
    """A `Spline` or `PiecewiseLinear` through host arrays t, values (n,): the builder stacks the
    functions of a driver family before they go to the device, so no array goes there alone."""
    return with_samples(_template(kind), np.asarray(t, float), np.asarray(values, float))


def _build(p: _Prepared, states, jacobian) -> None:
    """The trial's loads and its engine model, from its planar motion `states` and d g / d c `jacobian`."""
    sag, ts = p.sag, p.ts
    p.states, p.jacobian = states, jacobian
    p.loads, p.load_source, assigned = _loads(sag, p.external_loads, p.grf, ts, p.spline(ts))
    p.notes += assigned
    # built on knots padded to the trial's length bucket, so that every trial of a bucket makes arrays of one shape
    length = bucket(ts.size, SMALLEST_LENGTH)
    tp, g = pad_knots(ts, length), pad_rows(states.g, length)
    fn = lambda x: _host_function(PiecewiseLinear, tp, pad_samples(x, length))
    functions = [[_host_function(Spline, tp, g[:, j, a]) for a in range(3)] for j in range(len(sag.bodies))]
    planar = [
        (load.body, {"fx": fn(load.force[:, 0]), "fy": fn(load.force[:, 1]), "px": fn(load.point[:, 0]), "py": fn(load.point[:, 1]),
                     "tz": fn(load.torque)})
        for load in p.loads if load.body in sag.root_of and sag.root_of[load.body] != "ground"
    ]  # fmt: skip
    p.massless = [b.name for b in sag.bodies if b.mass <= 0 or b.izz <= 0]
    p.engine_model = sag.build(functions, states.q[0], planar, massless_floor=MASSLESS)


def _finish(p: _Prepared, reactions, engine: dict) -> InverseDynamicsResult:
    """The generalized forces of a prepared trial from its driver reactions (n, ndriver), checked
    and reported (`engine`: the compile and solve times of its batch)."""
    sag, osim, ts, loads, notes = p.sag, p.osim, p.ts, p.loads, p.notes
    values = sag.generalized_forces(reactions, p.engine_model.driver_names, p.jacobian)  # (n, len(in_plane))
    columns = tuple(name + ("_moment" if osim.coordinates[name].motion_type == ROTATIONAL else "_force") for name in sag.in_plane)

    body_mass = osim.total_mass if p.mass is None else float(p.mass)
    notes += _guards(sag, ts, columns, values, loads, body_mass)
    if p.massless:
        notes.append(f"{osim.source}: {len(p.massless)} bod(ies) without mass or inertia ({', '.join(p.massless[:6])}); "
                     "their inertial loads are zero, as in OpenSim")  # fmt: skip
    included = _forces_opensim_includes(osim, p.spec.forces_to_exclude) if p.spec is not None else []
    if included:
        kinds = sorted({kind for kind, _ in included})
        notes.append(f"with this setup OpenSim's InverseDynamicsTool would include {len(included)} force element(s) of the model "
                     f"({', '.join(kinds)}) that jaxmbd does not model; jaxmbd's moments equal OpenSim's with them excluded")  # fmt: skip
    deviation = _deviation(sag, p.coords, p.start, p.stop)
    notes += deviation.pop("notes")
    for note in notes:
        warnings.warn(note, AnalysisWarning, stacklevel=3)
    report = {
        "analysis": "inverse-dynamics", "form": "opensim", "model": p.model, "model_version": osim.version,
        "coordinates": p.coordinates, "external_loads": p.external_loads, "ground_reactions": p.load_source,
        "setup": p.setup,
        "t0": float(ts[0]), "t1": float(ts[-1]), "samples": int(ts.size), "cutoff_hz": p.cutoff,
        "angles_in_degrees": p.coords.in_degrees, "angle_unit_from": p.coords.unit_source,
        "coordinates_at_default": list(p.coords.missing), "columns": list(columns),
        "loads": [{"name": load.name, "body": load.body} for load in loads],
        "planar_bodies": [{"name": b.name, "lumped": list(b.members), "mass_kg": b.mass} for b in sag.bodies],
        "model_forces_not_modelled": sorted({kind for kind, _ in osim.forces + osim.component_forces}), "body_mass_kg": body_mass,
        "forces_opensim_would_include": [name for _, name in included],
        **deviation, "warnings": notes, "engine": engine, "run_s": _time.perf_counter() - p.started,
    }  # fmt: skip
    return InverseDynamicsResult(ts, columns, values, notes, report, sag, unpad_functions(p.engine_model, ts.size), p.states, loads)


def _loads(sag: SagittalModel, external_loads, grf, ts, c):
    """(PlanarLoads, the load data file, notes) from an ExternalLoads xml (its datafile unless
    `grf` is given), or a GRF file alone (groups to the nearest bodies), or nothing."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", DataWarning)
        notes = []
        if external_loads is not None:
            xml = read_external_loads_file(_existing(external_loads, "external loads file"))
            data = grf or xml.datafile
            if data is None:
                raise ValueError(f"{xml.source}: the ExternalLoads file names no <datafile>; give the ground reaction file")
            source = _existing(data, f"ground reaction file (<datafile> of {xml.source})" if grf is None else "ground reaction file")
            loads = applied_loads(sag, source, list(xml.forces), ts, c, xml.source)
        elif grf is not None:
            source = _existing(grf, "ground reaction file")
            entries, notes = loads_by_nearest_body(sag, source, ts, c)
            loads = applied_loads(sag, source, entries, ts, c, source)
        else:
            source, loads = None, []
            notes.append("no external loads given: the moments are those of the motion alone")
    return loads, source, notes + [str(w.message) for w in caught]


def _guards(sag: SagittalModel, ts, columns, values, loads, body_mass: float) -> list[str]:
    """The plausibility checks of `checks` on a result: errors raise, warnings are returned."""
    osim = sag.osim
    gravity = float(np.linalg.norm(osim.gravity))
    checks.check_moments(ts, columns, values, body_mass)
    for load in loads:
        checks.check_ground_reactions(f"load {load.name!r} on {load.body}", ts, load.force, body_mass, gravity)
    notes = checks.check_segments(sag)
    root = sag.bodies[0].joint
    residual = [k for k, name in enumerate(sag.in_plane) if osim.coordinates[name].joint == root and osim.coordinates[name].motion_type != ROTATIONAL]
    notes += checks.check_residuals([columns[k] for k in residual], values[:, residual], body_mass, gravity)
    if loads:
        vertical = sum(load.force[:, 1] for load in loads)
        strikes = gait_events(ts, loads[0].force[:, 1], STANCE_FORCE).heel_strikes if len(ts) > 10 else []
        notes += checks.check_mass(body_mass, ts, vertical, list(strikes), gravity)
    return notes


#: Force elements that apply nothing without a control signal (inverse dynamics has none).
_CONTROLLED = ("CoordinateActuator", "PointActuator", "TorqueActuator", "ActivationCoordinateActuator")


def _forces_opensim_includes(osim, excluded) -> list[tuple[str, str]]:
    """(type, name) of the model's force elements that OpenSim's ID applies despite the setup's
    `forces_to_exclude` (names, or the groups All, Muscles, Actuators): it excludes only from
    the ForceSet, so forces among the model's components always act."""
    groups = {e.lower() for e in excluded}
    out = [f for f in osim.component_forces if f[0] not in _CONTROLLED]
    for kind, name in osim.forces:
        muscle = kind.endswith("Muscle")
        dropped = name in excluded or "all" in groups or (muscle and ("muscles" in groups or "actuators" in groups))
        if kind not in _CONTROLLED and not dropped:
            out.append((kind, name))
    return out


def _deviation(sag: SagittalModel, coords, start: int, stop: int) -> dict:
    """How far the trial leaves the plane: out-of-plane coordinates that move, tilted axes."""
    window = coords.values[start : stop + 1]
    moving = {}
    for k, name in enumerate(sag.coordinates):
        if name in sag.in_plane:
            continue
        spread = float(np.ptp(window[:, k]))
        if sag.osim.coordinates[name].motion_type == ROTATIONAL:
            spread = math.degrees(spread)
        moving[name] = spread
    tilted = {name: round(sag.axis_tilt_deg[name], 2) for name in sag.in_plane if sag.axis_tilt_deg[name] > 1.0}
    notes = []
    big = {n: v for n, v in moving.items() if v > OUT_OF_PLANE_MOTION_DEG and sag.osim.coordinates[n].motion_type == ROTATIONAL}
    if big:
        notes.append("out-of-plane coordinates move in this trial (range, deg: "
                     + ", ".join(f"{n} {v:.1f}" for n, v in sorted(big.items(), key=lambda x: -x[1])[:8])
                     + "); the planar model follows their effect on the sagittal geometry but not their 3-D dynamics, "
                     "so the moments deviate from a 3-D analysis (docs/datasets.md gives measured deviations)")  # fmt: skip
    if tilted:
        notes.append("joint axes tilted from the sagittal normal in the default pose (deg: "
                     + ", ".join(f"{n} {v:.1f}" for n, v in tilted.items()) + "); their moments are planar projections")
    return {"out_of_plane_ranges": moving, "in_plane_axis_tilt_deg": tilted, "notes": notes}
