"""Batched design sweeps: many variants of one model, one jitted vmapped analysis, one CSV row each.

A `Design` names the free model leaves (`Variable`: a `ParameterSet` path with a range) and draws
design points from a sampler (grid, random, Latin hypercube, or an explicit table). `sweep` runs
one analysis ("kinematics" for driven models, "simulate" for forward dynamics, "inverse_dynamics"
along a measured motion: the model's drivers replaced by an angle driver through data) on every design:
jit once, `vmap` over chunks of designs, each chunk sharded over all local devices along a 1-D
mesh, and appends each chunk's rows to a CSV at once (flushed and fsynced), so an interrupted
sweep loses only the chunk in flight and `resume=True` continues after the rows already written.
The output folder holds one sweep only (`sweep_store`: configuration fingerprint in
sweep_meta.json, atomic rewrites, a writer lock). Design values outside the physical range of
the leaf they set (`check_physical`) are refused before anything runs. Each design
carries its own status (`STATUS`: the `jaxmbd.RESULTS` codes 0-5, plus the sweep's own checks
10 "near-singular posture" (singularity margin below `Analysis.min_margin`) and 11 "branch jump"
(a body coordinate moving more than `Analysis.max_jump` between two samples)) and failure time;
a failing design never stops the others. With several `jax.distributed` processes, process p
runs the designs with index % nprocess == p and writes sweep-<p>.csv (`merge_tables` joins them).

Metrics per design (names carry the quantity; units in `units.json` beside the CSV):
`<driver>_reaction_peak`, `<driver>_reaction_rms` (N or N m: the driver's force or torque),
`<driver>_work` (J: integral of the power P = reaction * f'(t), f the driver's prescribed
coordinate, trapezoid rule; P > 0 when the driver feeds energy in), `<driver>_power_peak` (W, max |P|),
`<joint>_force_peak`, `<joint>_force_rms` (N: |(Fx, Fy)| of each joint's reaction on its first
body), `<coordinate>_range` (m or rad: max - min of a chosen body coordinate), `max_violation`
(m or rad: max |Phi|) and `singularity_margin` (min over the saved times of the smallest singular
value of the constraint Jacobian Phi_q, by `jaxmbd.smallest_singular_values`: inverse iteration
warm-started along the motion, its minimum recomputed by the exact Jacobi SVD) and `<name>_tracking_rms` (m or rad: RMS of a coordinate minus data interpolated
linearly at the saved times, over the samples inside the data's time span). Metrics use only
the samples before `t_fail_s`; a design failing at t0 has nan ones.
"""

import csv
import dataclasses
import itertools
import json
import math
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from jaxmbd import (
    PHYSICAL_BOUNDS, RESULTS, AbstractContact, AbstractFixedStep, AngleDriver, Checks, ConfigurationError, Distance,
    ModelBuilder, ModelError, RelativeAngleDriver, RotationalSpringDamper, SpringDamper, Spline, State, assemble,
    check_constraint_rank, check_fully_driven, check_time_grid, kinematics, simulate,
    smallest_singular_values, solver_named,
)

from . import sweep_store as store
from .params import _PATH, Parameter, ParameterSet

SAMPLERS = ("grid", "random", "lhs", "table")
ANALYSES = ("kinematics", "simulate", "inverse_dynamics")
COORDINATES = {"x": 0, "y": 1, "phi": 2}
CSV_NAME, UNITS_NAME = "sweep.csv", "units.json"
MOTION_DRIVER = "motion"  # the angle driver that "inverse_dynamics" puts in place of the model's drivers


class SWEEP_RESULTS:
    """Status codes of the sweep's own checks, after `jaxmbd.RESULTS`' 0-5."""

    near_singular = 10
    branch_jump = 11


STATUS = {**RESULTS.messages, SWEEP_RESULTS.near_singular: "near-singular posture", SWEEP_RESULTS.branch_jump: "branch jump"}


# design ------------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Variable:
    """One design variable: a model path (see `jaxmbd.fitting.params`) in [min, max].

    `n`: number of grid levels (grid sampler); `name`: CSV column, default the path; `unit`.
    """

    path: str
    min: float
    max: float
    n: int | None = None
    name: str | None = None
    unit: str = ""

    @property
    def label(self):
        return self.name or self.path


@dataclasses.dataclass(frozen=True)
class Design:
    """The design variables and their samplers; every sampler returns values (ndesign, nvar)."""

    variables: tuple

    def __post_init__(self):
        object.__setattr__(self, "variables", tuple(self.variables))
        if not self.variables:
            raise ConfigurationError("a design needs at least one variable")
        for v in self.variables:
            if not v.max >= v.min:
                raise ConfigurationError(f"design variable {v.label!r}: max {v.max} below min {v.min}")

    @property
    def names(self):
        return tuple(v.label for v in self.variables)

    def _scale(self, u):
        lo = np.array([v.min for v in self.variables], float)
        hi = np.array([v.max for v in self.variables], float)
        return lo + u * (hi - lo)

    def grid(self):
        """Full factorial grid, `Variable.n` levels each (end points included); last varies fastest."""
        for v in self.variables:
            if not v.n or v.n < 1:
                raise ConfigurationError(f"grid sampler: design variable {v.label!r} needs n >= 1 levels")
        levels = [np.linspace(v.min, v.max, v.n) for v in self.variables]
        return np.array(list(itertools.product(*levels)), float).reshape(-1, len(self.variables))

    def random(self, n, seed=0):
        """n designs uniform in the box, reproducible from `seed`."""
        return self._scale(np.random.default_rng(seed).random((int(n), len(self.variables))))

    def lhs(self, n, seed=0):
        """Latin hypercube of n designs: each variable's range cut in n equal strata, exactly one
        design in each, strata paired at random (reproducible from `seed`)."""
        rng = np.random.default_rng(seed)
        n = int(n)
        u = np.stack([(rng.permutation(n) + rng.random(n)) / n for _ in self.variables], axis=1)
        return self._scale(u)

    def table(self, file):
        """Designs read from a CSV file with one column per variable (named by its label)."""
        with open(file, newline="") as f:
            rows = list(csv.DictReader(f))
        missing = [k for k in self.names if rows and k not in rows[0]]
        if not rows or missing:
            raise ModelError(f"{file}: design table needs rows and the columns {list(self.names)} (missing {missing})")
        return np.array([[float(r[k]) for k in self.names] for r in rows], float)

    def sample(self, kind, n=None, seed=0, file=None):
        """Dispatch on `kind` in SAMPLERS."""
        if kind == "grid":
            return self.grid()
        if kind == "random":
            return self.random(n, seed)
        if kind == "lhs":
            return self.lhs(n, seed)
        if kind == "table":
            return self.table(file)
        raise ConfigurationError(f"unknown sampler {kind!r}; use one of {SAMPLERS}")

    def parameter_set(self, model):
        """`ParameterSet` with identity transforms: z = physical values in variable order."""
        return ParameterSet(model, [Parameter(v.path, unit=v.unit, name=v.label) for v in self.variables])


# physical ranges ----------------------------------------------------------------------------------
# The lower bound (`jaxmbd.Bound`: value, strict) of each leaf a design may set, by the engine's
# rule for its quantity (`jaxmbd.PHYSICAL_BOUNDS`, which `ModelBuilder` and the model-file reader
# apply too; springs and dampers, which the builder does not check, by their physical range:
# stiffness, damping and free length >= 0). Other leaves (points, angles, driver functions,
# preloads) are unbounded.
_BODY_QUANTITIES = {"mass": "mass", "inertia": "inertia"}
_LEAF_QUANTITIES = (
    (Distance, {"length": "length"}),
    (SpringDamper, {"k": "spring_stiffness", "c": "spring_damping", "l0": "free_length"}),
    (RotationalSpringDamper, {"k": "spring_stiffness", "c": "spring_damping"}),
    (AbstractContact, {"stiffness": "contact_stiffness", "exponent": "exponent", "smoothing": "smoothing",
                       "approach_velocity": "approach_velocity", "damping": "contact_damping", "mu": "mu",
                       "radius": "radius", "radius_i": "radius", "radius_j": "radius"}),
)


def lower_bound(model, path):
    """(bound, strict) that the leaf at parameter path `path` must exceed (strict) or reach, or
    None where it is unbounded (or the path is not understood: `ParameterSet` says why)."""
    match = _PATH.match(path)
    if match is None:
        return None
    section, name, field, _ = match.groups()
    if section == "bodies":
        return PHYSICAL_BOUNDS.get(_BODY_QUANTITIES.get(field, ""))
    if section == "forces":
        owners = [f for f in model.forces if f.name == name]
    else:
        owners = [g for g in (model.joints if section == "joints" else model.drivers) if name in g.names]
    for cls, quantities in _LEAF_QUANTITIES:
        if owners and isinstance(owners[0], cls):
            return PHYSICAL_BOUNDS.get(quantities.get(field, ""))
    return None


def check_physical(model, design: Design, values, what="design"):
    """Refuse design values (ndesign, nvar) that are not finite or lie outside the physical
    range of the leaf they set (`lower_bound`). **Raises** `ModelError` naming the variable,
    the first offending value and its index (row of `values`)."""
    values = np.asarray(values, float).reshape(-1, len(design.variables))
    for k, v in enumerate(design.variables):
        x = values[:, k]
        bound = lower_bound(model, v.path)
        bad = ~np.isfinite(x) if bound is None else ~bound.admits(x)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            rule = "finite" if bound is None else bound.rule
            raise ModelError(f"design variable {v.label!r} ({v.path}): {what} index {i} has the value "
                             f"{float(x[i])!r}, outside its physical range (must be {rule}; {int(bad.sum())} of "
                             f"{len(x)} {what}s are); narrow its min/max")


# analysis and metrics -------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Motion:
    """A measured motion: body `body`'s angle phi = offset + scale * value(t) (rad), through the
    samples `t` (s) and `value` by a cubic spline (e.g. knee flexion theta with scale -1 and
    offset -pi/2 for a tibia hanging from a fixed femur)."""

    body: str
    t: tuple
    value: tuple
    scale: float = 1.0
    offset: float = 0.0


@dataclasses.dataclass(frozen=True)
class Analysis:
    """What to run on each design: "kinematics" (zero-dof models), "simulate" (dynamics with
    `integrator` a name of `jaxmbd.SOLVERS`, "rk4" or "gill" for fixed steps, from `model.q0`,
    `qd0` assembled onto the design's constraints)
    or "inverse_dynamics" (the kinematics and multipliers of the model with its drivers replaced
    by `motion`: the driver "motion" then carries the moment the measured motion needs), on
    t0, t0 + dt, ..., t1 (s). `max_violation` (m or rad) fails a simulation that loses its
    constraints. Sweep checks (None: off): `min_margin` flags a design whose singularity margin
    falls below it (status 10), `max_jump` (m or rad) one whose body coordinates move more than
    that between consecutive samples (status 11, a jump of assembly branch)."""

    type: str = "kinematics"
    t1: float = 1.0
    dt: float = 0.01
    t0: float = 0.0
    integrator: str = "rk4"
    max_violation: float = 1e-3
    min_margin: float | None = None
    max_jump: float | None = None
    motion: Motion | None = None

    def __post_init__(self):
        if self.type not in ANALYSES:
            raise ConfigurationError(f"unknown analysis {self.type!r}; use one of {ANALYSES}")
        if (self.type == "inverse_dynamics") != (self.motion is not None):
            raise ConfigurationError('analysis "inverse_dynamics" needs a motion, and only it takes one')
        try:
            solver_named(self.integrator)
        except ValueError as error:
            raise ConfigurationError(f"analysis: {error}") from None


def analysis_model(model, analysis: Analysis):
    """The model an analysis runs: for "inverse_dynamics" its drivers replaced by one angle
    driver "motion" through the measured data (idempotent); else the model itself."""
    motion = analysis.motion
    if motion is None:
        return model
    if motion.body not in model.body_names:
        raise ModelError(f"motion body {motion.body!r} is not one of {list(model.body_names)}")
    values = motion.offset + motion.scale * np.asarray(motion.value, float)
    helper = ModelBuilder()
    for name in model.body_names:
        helper.body(name, 1.0, 1.0, (0.0, 0.0, 0.0))
    helper.angle_driver(motion.body, Spline(np.asarray(motion.t, float), values), name=MOTION_DRIVER)
    return model.replace(drivers=helper.build().drivers)


@dataclasses.dataclass(frozen=True)
class Tracking:
    """Data to track: body coordinate `coordinate` ("body.x|y|phi") against samples (`t` s,
    `value` m or rad); metric `<name>_tracking_rms`, name default the coordinate."""

    coordinate: str
    t: tuple
    value: tuple
    name: str | None = None

    @property
    def label(self):
        return self.name or self.coordinate


@dataclasses.dataclass(frozen=True)
class Metrics:
    """Which metrics: `coordinate` "body.x|y|phi" for a range of motion (None: none),
    `drivers`, `joints` (peak and RMS reactions), `power` (drivers' work and peak power),
    `singularity` (the margin), `tracking` (a tuple of `Tracking`)."""

    coordinate: str | None = None
    drivers: bool = True
    joints: bool = True
    singularity: bool = True
    power: bool = True
    tracking: tuple = ()

    def __post_init__(self):
        object.__setattr__(self, "tracking", tuple(self.tracking))


def _driver_unit(model, name):
    for g in model.drivers:
        if name in g.names:
            return "N m" if isinstance(g, (AngleDriver, RelativeAngleDriver)) else "N"
    return ""


def _coordinate(model, spec):
    body, _, axis = spec.rpartition(".")
    if body not in model.body_names or axis not in COORDINATES:
        raise ModelError(f"metric coordinate {spec!r}: use <body>.x|y|phi with a body of {list(model.body_names)}")
    return model.body_names.index(body), COORDINATES[axis]


def metric_units(model, metrics: Metrics) -> dict:
    """{metric column: unit} for `model` (the names `sweep` writes, in order)."""
    units = {}
    driver_names = [n for g in model.drivers for n in g.names]
    if metrics.drivers:
        for n in driver_names:
            u = _driver_unit(model, n)
            units[f"{n}_reaction_peak"] = u
            units[f"{n}_reaction_rms"] = u
            if metrics.power:
                units[f"{n}_work"] = "J"
                units[f"{n}_power_peak"] = "W"
    if metrics.joints:
        for n in dict.fromkeys(model.row_names()):
            if n not in driver_names:
                units[f"{n}_force_peak"] = "N"
                units[f"{n}_force_rms"] = "N"
    if metrics.coordinate:
        units[f"{metrics.coordinate}_range"] = "rad" if metrics.coordinate.endswith(".phi") else "m"
    for tr in metrics.tracking:
        units[f"{tr.label}_tracking_rms"] = "rad" if tr.coordinate.endswith(".phi") else "m"
    units["max_violation"] = "m or rad"
    if metrics.singularity:
        units["singularity_margin"] = "mixed (Phi_q entries are 1 or m)"
    return units


def _masked(x, valid, how):
    """Reduce x (ns, ...) over the valid samples (ns,) along axis 0: "peak" max |x|, "rms", "range"."""
    w = valid.reshape((-1,) + (1,) * (x.ndim - 1))
    count = jnp.sum(valid)
    empty = count == 0
    if how == "peak":
        out = jnp.max(jnp.where(w, jnp.abs(x), -jnp.inf), axis=0)
    elif how == "rms":
        out = jnp.sqrt(jnp.sum(jnp.where(w, x**2, 0.0), axis=0) / jnp.maximum(count, 1))
    else:
        out = jnp.max(jnp.where(w, x, -jnp.inf), axis=0) - jnp.min(jnp.where(w, x, jnp.inf), axis=0)
    return jnp.where(empty, jnp.nan, out)


def _margins(model, sol):
    """Smallest singular value of Phi_q at every saved time, (ns,)."""
    return smallest_singular_values(model, sol.t, sol.q)


def _checked_status(sol, analysis, margins):
    """(status, t_fail) after the sweep checks: the earliest flagged sample before the engine's
    own failure sets code 10 or 11 and its time (ties: near-singular)."""
    status, t_fail = sol.status, sol.t_fail
    flags = []
    if analysis.min_margin is not None:
        flags.append((SWEEP_RESULTS.near_singular, margins < analysis.min_margin))
    if analysis.max_jump is not None:
        jump = jnp.max(jnp.abs(jnp.diff(sol.q, axis=0)), axis=(1, 2)) > analysis.max_jump
        flags.append((SWEEP_RESULTS.branch_jump, jnp.concatenate([jnp.zeros(1, bool), jump])))
    for code, flag in flags:
        t_hit = jnp.min(jnp.where(flag, sol.t, jnp.inf))
        earlier = jnp.where(status == RESULTS.successful, jnp.isfinite(t_hit), t_hit < t_fail)
        status, t_fail = jnp.where(earlier, code, status), jnp.where(earlier, t_hit, t_fail)
    return status, t_fail


def _trapezoid(y, t, valid):
    """Integral of y (ns,) over t where both ends of an interval are valid."""
    both = valid[1:] & valid[:-1]
    return jnp.sum(jnp.where(both, 0.5 * (y[1:] + y[:-1]) * jnp.diff(t), 0.0))


def _design_metrics(model, sol, analysis, metrics):
    """(metric vector (nmetric,) in `metric_units` order, status, t_fail) of one solution."""
    margins = _margins(model, sol) if metrics.singularity or analysis.min_margin is not None else None
    status, t_fail = _checked_status(sol, analysis, margins)
    # A warning status (RESULTS.warnings) flags the run's accuracy, not a time after which it is void.
    valid = ~RESULTS.is_failure(status) | (sol.t < t_fail)
    out = []
    driver_names = list(sol.driver_names)
    if metrics.drivers and driver_names:
        drivers = model.prepared().drivers
        rates = jax.vmap(lambda t: jnp.concatenate([jnp.reshape(g.function(t)[1], -1) for g in drivers]))(sol.t)
        for k in range(len(driver_names)):
            out += [_masked(sol.driver_reactions[:, k], valid, "peak"), _masked(sol.driver_reactions[:, k], valid, "rms")]
            if metrics.power:
                power = sol.driver_reactions[:, k] * rates[:, k]
                work = jnp.where(jnp.sum(valid) > 0, _trapezoid(power, sol.t, valid), jnp.nan)
                out += [work, _masked(power, valid, "peak")]
    if metrics.joints:
        for k, n in enumerate(sol.reaction_names):
            if n not in driver_names:
                force = jnp.linalg.norm(sol.reactions[:, k, 0, :2], axis=-1)
                out += [_masked(force, valid, "peak"), _masked(force, valid, "rms")]
    if metrics.coordinate:
        body, axis = _coordinate(model, metrics.coordinate)
        out.append(_masked(sol.q[:, body, axis], valid, "range"))
    for tr in metrics.tracking:
        body, axis = _coordinate(model, tr.coordinate)
        td, vd = np.asarray(tr.t, float), np.asarray(tr.value, float)
        inside = valid & (sol.t >= td[0]) & (sol.t <= td[-1])
        out.append(_masked(sol.q[:, body, axis] - jnp.interp(sol.t, td, vd), inside, "rms"))
    out.append(_masked(sol.position_violation, valid, "peak"))
    if metrics.singularity:
        out.append(jnp.min(jnp.where(valid, jnp.asarray(margins), jnp.inf)))
    return jnp.stack(out), status, t_fail


def solve_design(model, pset, analysis, z):
    """The `Solution` of one design z (nvar,) (traceable: vmap, grad)."""
    t0, t1, dt = float(analysis.t0), float(analysis.t1), float(analysis.dt)
    m = pset.apply(None, z)
    if analysis.type == "simulate":
        q0, qd0, _ = assemble(m, t0)
        checks = Checks(max_violation=float(analysis.max_violation))
        sol = simulate(m, t1, dt, t0=t0, state0=State(q0, qd0), solver=_solver(analysis), checks=checks, throw=False)
    else:
        sol = kinematics(m, t1, dt, t0=t0, throw=False)
    return m, sol


def _solver(analysis):
    """The solver named by `analysis.integrator`, fixed-step ones without backward-pass
    checkpoints (a sweep runs forward; design optimisation keeps every step's stages)."""
    solver = solver_named(analysis.integrator)
    return dataclasses.replace(solver, checkpoint=False) if isinstance(solver, AbstractFixedStep) else solver


def _kinematic_steps(analysis):
    return check_time_grid(float(analysis.t0), float(analysis.t1), float(analysis.dt), "kinematics", allow_empty=True)


def evaluator(model, design: Design, analysis: Analysis, metrics: Metrics):
    """A jitted f(values (batch, nvar)) -> (metrics (batch, nmetric), status (batch,), t_fail (batch,))."""
    model = analysis_model(model, analysis)
    pset = design.parameter_set(model)
    if analysis.type != "simulate":
        _kinematic_steps(analysis)  # fail early on a bad time grid

    def one(z):
        return _design_metrics(*solve_design(model, pset, analysis, z), analysis, metrics)

    return jax.jit(jax.vmap(one))


_LAST = {}  # the last evaluator, so that a resumed or repeated sweep in one process compiles once


def _cached_evaluator(model, design, analysis, metrics):
    leaves, treedef = jax.tree_util.tree_flatten(model)
    paths = tuple(v.path for v in design.variables)  # names, ranges and levels do not change the function
    key = (paths, analysis, metrics, treedef, tuple((np.shape(x), np.asarray(x).tobytes()) for x in leaves))
    if key not in _LAST:
        _LAST.clear()
        _LAST[key] = evaluator(model, design, analysis, metrics)
    return _LAST[key]


# running ----------------------------------------------------------------------------------------------
def read_table(path) -> dict:
    """A sweep CSV as {column: array} (numbers as float, status as int, messages as str), by index;
    a last line cut by an interruption (no newline) is left out."""
    with open(path, newline="") as f:
        lines = f.read().splitlines(keepends=True)
    if lines and not lines[-1].endswith("\n"):
        lines = lines[:-1]
    rows = list(csv.DictReader(lines))
    rows.sort(key=lambda r: int(r["index"]))
    table = {}
    for key in (rows[0].keys() if rows else ()):
        values = [r[key] for r in rows]
        if key in ("index", "status"):
            table[key] = np.array(values, int)
        elif key == "status_message":
            table[key] = np.array(values, str)
        else:
            table[key] = np.array(values, float)
    return table


def sweep(model, design: Design, values, analysis: Analysis, metrics: Metrics = Metrics(), *, out,
          chunk=64, resume=False, progress=True, devices=None) -> dict:
    """Run `analysis` on every design point and write `out`/sweep.csv and `out`/units.json.

    **Arguments:** `values` (ndesign, nvar) from a `Design` sampler; `chunk` designs per vmapped
    call (rounded up to a multiple of the device count); `devices` default `jax.local_devices()`,
    a chunk is split over them along a 1-D mesh; `resume` keeps the complete rows already in the
    CSV (appending after them; a cut last line is dropped) and runs only the missing designs.
    Without `resume` a table already in `out` from the same configuration is replaced by a fresh
    run. The configuration is recorded in `out`/sweep_meta.json (see `sweep_store`). Under
    `jax.distributed` with P > 1 processes, process p takes the designs with index % P == p and
    writes `out`/sweep-<p>.csv. Also writes sweep.parquet when pyarrow is importable.

    **Returns** `read_table` of this process's finished CSV.

    **Raises** `ModelError` before anything runs when a design value is outside its physical
    range (`check_physical`), when `out` holds a sweep of another configuration (with or without
    `resume`; the message names the keys that changed) or a table of unknown origin, or when
    another live process is writing `out`; `OSError` from the disk, leaving the rows already
    written intact.
    """
    values = np.asarray(values, float).reshape(-1, len(design.variables))
    out = pathlib.Path(out)
    model = analysis_model(model, analysis)
    check_physical(model, design, values)
    if analysis.type != "simulate":
        check_fully_driven(model, "a kinematics sweep")
    check_constraint_rank(model, model.q0, analysis.t0, "sweep")
    units = metric_units(model, metrics)
    columns = ["index", *design.names, *units, "status", "status_message", "t_fail_s"]
    config = store.sweep_config(model, design, values, analysis, metrics)
    nproc, proc = jax.process_count(), jax.process_index()
    path = out / (CSV_NAME if nproc == 1 else f"sweep-{proc}.csv")
    mine = range(proc, len(values), nproc)
    out.mkdir(parents=True, exist_ok=True)
    with store.locked(out, ".lock" if nproc == 1 else f".lock-{proc}"):
        store.check_folder(out, config, columns, resume)
        store.atomic_write(out / UNITS_NAME, json.dumps(
            {**{v.label: v.unit for v in design.variables}, **units, "t_fail_s": "s"}, indent=2) + "\n")
        done = store.start_table(path, columns, resume, mine)
        todo = np.array([i for i in mine if i not in done], int)
        bar = _progress(len(mine), len(mine) - len(todo), progress)
        _run(path, _cached_evaluator(model, design, analysis, metrics), values, todo, chunk, devices, bar)
        bar.close()
        table = read_table(path)
        _write_parquet(table, path.with_suffix(".parquet"))
    return table


def _run(path, evaluate, values, todo, chunk, devices, bar):
    """Evaluate the designs `todo` chunk by chunk, appending each chunk's rows to the table at `path`."""
    devices = list(jax.local_devices() if devices is None else devices)
    sharding = NamedSharding(Mesh(np.array(devices), ("designs",)), PartitionSpec("designs"))
    size = max(1, math.ceil(int(chunk) / len(devices))) * len(devices)
    with open(path, "a", newline="") as handle:
        for start in range(0, len(todo), size):
            idx = todo[start : start + size]
            batch = values[np.concatenate([idx, np.full(size - len(idx), idx[-1])])]  # pad: repeat the last
            m, status, t_fail = jax.device_get(evaluate(jax.device_put(jnp.asarray(batch), sharding)))
            store.append_rows(handle, [
                [int(i), *map(repr, values[i].tolist()), *map(repr, np.asarray(m[r], float).tolist()),
                 int(status[r]), STATUS.get(int(status[r]), "unknown status"), repr(float(t_fail[r]))]
                for r, i in enumerate(idx)
            ])
            bar.update(len(idx))


def merge_tables(out) -> dict:
    """Join the per-process sweep-<p>.csv of a multi-process sweep into `out`/sweep.csv (by index,
    the complete rows of each; written through a temporary file); returns its `read_table`.
    **Raises** `ModelError` without `out`/sweep_meta.json or where a part is not of that sweep."""
    out = pathlib.Path(out)
    parts = sorted(out.glob("sweep-*.csv"))
    meta = store.read_meta(out)
    if not parts or meta is None:
        raise ModelError(f"{out}: no sweep-<process>.csv with a {store.META_NAME} to merge")
    columns, every = meta["columns"], range(int(meta["config"]["values"]["n"]))
    with store.locked(out):
        rows = {}
        for part in parts:
            for i, line in store.complete_rows(part, columns, every).items():
                rows.setdefault(i, line)
        store.atomic_write(out / CSV_NAME, store.csv_line(columns) + "".join(rows[i] for i in sorted(rows)))
        return read_table(out / CSV_NAME)


def _write_parquet(table, path):
    try:
        import pyarrow as pa  # pyright: ignore[reportMissingImports]  # optional: no Parquet copy without it
        import pyarrow.parquet as pq  # pyright: ignore[reportMissingImports]  # (see above)
    except ImportError:
        return
    with store.replacing(path) as tmp:
        pq.write_table(pa.table({k: np.asarray(v) for k, v in table.items()}), tmp)


class _NoBar:
    def update(self, n):
        pass

    def close(self):
        pass


def _progress(total, initial, enabled):
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="design", desc="sweep", smoothing=0.1)

