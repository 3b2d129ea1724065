"""Batched design sweeps: many variants of one model, one jitted vmapped analysis, one CSV row each.

A `Design` names the free model leaves (`Variable`: a `ParameterSet` path with a range) and draws
design points from a sampler (grid, random, Latin hypercube, or an explicit table). `sweep` runs
one analysis ("kinematics" for driven models, "simulate" for forward dynamics) on every design:
jit once, `vmap` over chunks of designs, each chunk sharded over all local devices along a 1-D
mesh, and appends each chunk's rows to a CSV at once (flushed), so an interrupted sweep loses
only the chunk in flight and `resume=True` continues after the rows already written. Each design
carries its own status (`jaxmbd.RESULTS`) and failure time; a failing design never stops others.

Metrics per design (names carry the quantity; units in `units.json` beside the CSV):
`<driver>_reaction_peak`, `<driver>_reaction_rms` (N or N m: the driver's force or torque),
`<joint>_force_peak`, `<joint>_force_rms` (N: |(Fx, Fy)| of each joint's reaction on its first
body), `<coordinate>_range` (m or rad: max - min of a chosen body coordinate), `max_violation`
(m or rad: max |Phi|) and `singularity_margin` (min over the saved times of the smallest singular
value of the constraint Jacobian Phi_q, exact by `jaxmbd._svd.svd_jacobi`; the cheaper inverse-
iteration `smallest_singular_estimate` overestimated it by 45-85 % on the slider-crank, so it is
not used). Metrics use only the samples before `t_fail_s`; a design failing at t0 has nan ones.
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

from jaxmbd import RESULTS, ModelError
from jaxmbd._checks import check_constraint_rank
from jaxmbd._constraints.drivers import AngleDriver, RelativeAngleDriver
from jaxmbd._integrate import _simulate, _steps
from jaxmbd._kinematics import _assemble, _check_square, _kinematics
from jaxmbd._svd import svd_jacobi
from jaxmbd._system import constraint_system, prepare

from .params import Parameter, ParameterSet

SAMPLERS = ("grid", "random", "lhs", "table")
ANALYSES = ("kinematics", "simulate")
COORDINATES = {"x": 0, "y": 1, "phi": 2}
CSV_NAME, UNITS_NAME = "sweep.csv", "units.json"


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
            raise ModelError("a design needs at least one variable")
        for v in self.variables:
            if not v.max >= v.min:
                raise ModelError(f"design variable {v.label!r}: max {v.max} below min {v.min}")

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
                raise ModelError(f"grid sampler: design variable {v.label!r} needs n >= 1 levels")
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
        raise ModelError(f"unknown sampler {kind!r}; use one of {SAMPLERS}")

    def parameter_set(self, model):
        """`ParameterSet` with identity transforms: z = physical values in variable order."""
        return ParameterSet(model, [Parameter(v.path, unit=v.unit, name=v.label) for v in self.variables])


# analysis and metrics -------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Analysis:
    """What to run on each design: "kinematics" (zero-dof models) or "simulate" (dynamics with
    `integrator` "rk4" or "gill", from `model.q0`, `qd0` assembled onto the design's constraints),
    on t0, t0 + dt, ..., t1 (s). `max_violation` (m or rad) fails a simulation that loses its
    constraints."""

    type: str = "kinematics"
    t1: float = 1.0
    dt: float = 0.01
    t0: float = 0.0
    integrator: str = "rk4"
    max_violation: float = 1e-3

    def __post_init__(self):
        if self.type not in ANALYSES:
            raise ModelError(f"unknown analysis {self.type!r}; use one of {ANALYSES}")


@dataclasses.dataclass(frozen=True)
class Metrics:
    """Which metrics: `coordinate` "body.x|y|phi" for a range of motion (None: none),
    `drivers`, `joints` (peak and RMS reactions), `singularity` (the margin)."""

    coordinate: str | None = None
    drivers: bool = True
    joints: bool = True
    singularity: bool = True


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
    if metrics.joints:
        for n in dict.fromkeys(model.row_names()):
            if n not in driver_names:
                units[f"{n}_force_peak"] = "N"
                units[f"{n}_force_rms"] = "N"
    if metrics.coordinate:
        units[f"{metrics.coordinate}_range"] = "rad" if metrics.coordinate.endswith(".phi") else "m"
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


def _design_metrics(model, sol, analysis, metrics):
    """(metric vector (nmetric,) in `metric_units` order, status, t_fail) of one solution."""
    valid = (sol.status == RESULTS.successful) | (sol.t < sol.t_fail)
    out = []
    driver_names = list(sol.driver_names)
    if metrics.drivers:
        for k in range(len(driver_names)):
            out += [_masked(sol.driver_reactions[:, k], valid, "peak"), _masked(sol.driver_reactions[:, k], valid, "rms")]
    if metrics.joints:
        for k, n in enumerate(sol.reaction_names):
            if n not in driver_names:
                force = jnp.linalg.norm(sol.reactions[:, k, 0, :2], axis=-1)
                out += [_masked(force, valid, "peak"), _masked(force, valid, "rms")]
    if metrics.coordinate:
        body, axis = _coordinate(model, metrics.coordinate)
        out.append(_masked(sol.q[:, body, axis], valid, "range"))
    out.append(_masked(sol.position_violation, valid, "peak"))
    if metrics.singularity:
        prepared = prepare(model)

        def smin(t, q):
            return svd_jacobi(constraint_system(prepared, q, jnp.zeros_like(q), t).jac.T)[0][-1]

        s = jax.vmap(smin)(sol.t, sol.q)
        out.append(jnp.min(jnp.where(valid, s, jnp.inf)))
    return jnp.stack(out), sol.status, sol.t_fail


def evaluator(model, design: Design, analysis: Analysis, metrics: Metrics):
    """A jitted f(values (batch, nvar)) -> (metrics (batch, nmetric), status (batch,), t_fail (batch,))."""
    pset = design.parameter_set(model)
    t0, t1, dt = float(analysis.t0), float(analysis.t1), float(analysis.dt)
    if analysis.type == "kinematics":
        nsteps = (t1 - t0) / dt
        if not (dt > 0 and t1 >= t0) or abs(nsteps - round(nsteps)) > 1e-6 * max(1.0, nsteps):
            raise ValueError(f"need t1 >= t0, dt > 0 and (t1 - t0)/dt whole, got t0={t0}, t1={t1}, dt={dt}")
        nsteps = round(nsteps)
    else:
        nsteps = _steps(t0, t1, dt, 1)

    def one(z):
        m = pset.apply(None, z)
        if analysis.type == "kinematics":
            sol = _kinematics(m, m.q0, t0=t0, dt=dt, nsteps=nsteps, tol=1e-12, max_iter=50)
        else:
            q0, qd0, _ = _assemble(m, t0, None, None, tol=1e-12, max_iter=50)
            sol = _simulate(
                m, q0, qd0, t0=t0, t1=t1, dt=dt, nsteps=nsteps, integrator=analysis.integrator, save_every=1,
                project_steps=False, checkpoint=False, unroll=1, rtol=1e-8, atol=1e-8, max_steps=100_000,
                max_violation=float(analysis.max_violation),
            )
        return _design_metrics(m, sol, analysis, metrics)

    return jax.jit(jax.vmap(one))


_LAST = {}  # the last evaluator, so that a resumed or repeated sweep in one process compiles once


def _cached_evaluator(model, design, analysis, metrics):
    leaves, treedef = jax.tree_util.tree_flatten(model)
    key = (design, analysis, metrics, treedef, tuple((np.shape(x), np.asarray(x).tobytes()) for x in leaves))
    if key not in _LAST:
        _LAST.clear()
        _LAST[key] = evaluator(model, design, analysis, metrics)
    return _LAST[key]


# running ----------------------------------------------------------------------------------------------
def _read_rows(path, columns):
    """Complete rows of an existing sweep CSV; a last line without its newline (cut by an
    interruption) is dropped, so that design is run again."""
    lines = pathlib.Path(path).read_text().splitlines(keepends=True)
    if lines and not lines[-1].endswith("\n"):
        lines = lines[:-1]
    rows = list(csv.reader(lines))
    if not rows:
        return []
    if rows[0] != columns:
        raise ModelError(f"{path}: cannot resume, its columns differ from this sweep's ({rows[0][:4]}...)")
    return [row for row in rows[1:] if len(row) == len(columns)]


def read_table(path) -> dict:
    """A sweep CSV as {column: array} (numbers as float, status as int, messages as str), by index."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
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
    a chunk is split over them along a 1-D mesh; `resume` keeps the rows already in the CSV and
    runs only the missing designs. **Returns** `read_table` of the finished CSV.
    """
    values = np.asarray(values, float).reshape(-1, len(design.variables))
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if analysis.type == "kinematics":
        _check_square(model, "a kinematics sweep")
    check_constraint_rank(model, model.q0, analysis.t0, "sweep")
    units = metric_units(model, metrics)
    columns = ["index", *design.names, *units, "status", "status_message", "t_fail_s"]
    (out / UNITS_NAME).write_text(json.dumps(
        {**{v.label: v.unit for v in design.variables}, **units, "t_fail_s": "s"}, indent=2) + "\n")
    path = out / CSV_NAME
    kept = _read_rows(path, columns) if resume and path.is_file() else []
    done = {int(r[0]) for r in kept}
    todo = np.array([i for i in range(len(values)) if i not in done], int)

    devices = list(jax.local_devices() if devices is None else devices)
    sharding = NamedSharding(Mesh(np.array(devices), ("designs",)), PartitionSpec("designs"))
    size = max(1, math.ceil(int(chunk) / len(devices))) * len(devices)
    evaluate = _cached_evaluator(model, design, analysis, metrics)
    bar = _progress(len(values), len(done), progress)
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerows([columns, *kept])  # resume: the complete rows again, a cut one dropped
        handle.flush()
        for start in range(0, len(todo), size):
            idx = todo[start : start + size]
            batch = values[np.concatenate([idx, np.full(size - len(idx), idx[-1])])]  # pad: repeat the last
            m, status, t_fail = jax.device_get(evaluate(jax.device_put(jnp.asarray(batch), sharding)))
            for r, i in enumerate(idx):
                code = int(status[r])
                writer.writerow([int(i), *map(repr, values[i].tolist()), *map(repr, np.asarray(m[r], float).tolist()),
                                 code, RESULTS.messages.get(code, "unknown status"), repr(float(t_fail[r]))])
            handle.flush()
            bar.update(len(idx))
    bar.close()
    return read_table(path)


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

