"""From sweep to optimum: gradient-based design optimisation started from the best designs.

Each start z (nvar,) maps to an unconstrained u with z = lo + (hi - lo) sigmoid(u), so every
iterate stays inside the design ranges. The objective and the metric bounds (`MetricBound`: a
metric >= min and/or <= max) use smooth versions of the sweep's metrics, reverse-mode
differentiated through the engine's analysis; the bounds enter an augmented Lagrangian
(multiplier updates lambda <- max(0, lambda + rho g), rho x 10 while the violation does not
halve), each inner problem solved by optax L-BFGS. Smooth metrics (`smooth_metric`):

- peaks (`*_reaction_peak`, `*_force_peak`, `*_power_peak`): log-mean-exp of |x| with
  temperature ptp(|x|) / `p` (a smooth max no larger than the true peak, within ptp log(ns) / p);
- `<coordinate>_range`: the same smooth max of x minus the smooth min: never above the true
  range, so a range bound that holds smoothly holds exactly;
- RMS (`*_reaction_rms`, `*_force_rms`) and `<driver>_work` (trapezoid): already smooth;
- `singularity_margin`: min over the samples of the smallest singular value of Phi_q
  (`jnp.linalg.svd`; a min, differentiable almost everywhere).

Results are checked with the exact (hard) metrics of the sweep's evaluator and written, one row
per start, to DIR/optimized.csv.
"""

import dataclasses
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import optax

import jaxmbd
from jaxmbd import RESULTS, ModelError, constraint_system

from jaxmbd.files import write_csv

from . import store
from .analysis import analysis_model, solve_design
from .design import check_physical
from .metrics import STATUS, coordinate_index, metric_units, trapezoid
from .run import evaluator
from .table import CSV_NAME, read_table

OPTIMIZED_NAME = "optimized.csv"


@dataclasses.dataclass(frozen=True)
class MetricBound:
    """metric >= `min` and/or metric <= `max` (units of the metric)."""

    metric: str
    min: float | None = None
    max: float | None = None


def smooth_max(x, p):
    """Smooth max of x (ns,): log-mean-exp at temperature ptp(x) / p; <= max(x)."""
    top = jax.lax.stop_gradient(jnp.max(x))
    scale = jax.lax.stop_gradient(jnp.ptp(x)) / p + 1e-300
    return top + scale * jnp.log(jnp.mean(jnp.exp((x - top) / scale)))


def smooth_metric(model, sol, name, p=100.0):
    """The differentiable version of sweep metric `name` on one solution (see module docstring)."""
    drivers = list(sol.driver_names)
    joints = list(sol.reaction_names)
    stem, _, kind = name.rpartition("_")
    if name == "singularity_margin":
        m = model.prepared()
        jac = jax.vmap(lambda t, q: constraint_system(m, q, jnp.zeros_like(q), t).jac)(sol.t, sol.q)
        return jnp.min(jnp.linalg.svd(jac, compute_uv=False)[:, -1])
    if kind == "range":
        body, axis = coordinate_index(model, stem)
        x = sol.q[:, body, axis]
        return smooth_max(x, p) + smooth_max(-x, p)
    if stem.endswith("_reaction") and stem[: -len("_reaction")] in drivers:
        x = sol.driver_reactions[:, drivers.index(stem[: -len("_reaction")])]
    elif stem.endswith("_power") or (kind == "work" and stem in drivers):
        k = drivers.index(stem.removesuffix("_power"))
        d = model.prepared().drivers
        rate = jax.vmap(lambda t: jnp.concatenate([jnp.reshape(g.function(t)[1], -1) for g in d]))(sol.t)[:, k]
        x = sol.driver_reactions[:, k] * rate
        if kind == "work":
            return trapezoid(x, sol.t, jnp.ones_like(sol.t, bool))
    elif stem.endswith("_force") and stem[: -len("_force")] in joints:
        x = jnp.linalg.norm(sol.reactions[:, joints.index(stem[: -len("_force")]), 0, :2], axis=-1)
    else:
        raise ModelError(f"no differentiable version of metric {name!r}")
    if kind == "peak":
        return smooth_max(jnp.abs(x), p)
    if kind == "rms":
        return jnp.sqrt(jnp.mean(x**2))
    raise ModelError(f"no differentiable version of metric {name!r}")


def _problem(model, design, analysis, objective, bounds, p):
    """f(u) -> (objective, g (ncon,): <= 0 when met, each scaled by its bound), and u <-> z."""
    model = analysis_model(model, analysis)
    pset = design.parameter_set(model)
    lo = jnp.array([v.min for v in design.variables], float)
    hi = jnp.array([v.max for v in design.variables], float)
    to_z = lambda u: lo + (hi - lo) * jax.nn.sigmoid(u)

    def f(u):
        m, sol = solve_design(model, pset, analysis, to_z(u))
        g = []
        for c in bounds:
            value = smooth_metric(m, sol, c.metric, p)
            if c.min is not None:
                g.append((c.min - value) / max(abs(c.min), 1e-12))
            if c.max is not None:
                g.append((value - c.max) / max(abs(c.max), 1e-12))
        return smooth_metric(m, sol, objective, p), jnp.stack(g) if g else jnp.zeros(0)

    def to_u(z):
        w = np.clip((np.asarray(z, float) - np.asarray(lo)) / np.where(hi > lo, hi - lo, 1.0), 1e-4, 1 - 1e-4)
        return jnp.log(w / (1 - w))

    return f, to_z, to_u


def optimize_designs(model, design, analysis, objective, starts, bounds=(), *, sense="min", p=100.0,
                     steps=60, outer=8, tol=1e-4, progress=False):
    """Optimise `objective` (a metric name, `sense` "min" | "max") from each row of `starts`
    (k, nvar), subject to `bounds` (a sequence of `MetricBound`). **Returns** a list of dicts: start, z (nvar,), objective (smooth) at start and
    end, g (scaled bound values, <= 0 met), iterations. **Raises** `ModelError` where a
    start, or a design just inside a range's min (iterates stay in (min, max)), is outside the
    physical range of the leaf it sets (`check_physical`)."""
    _check_designs(model, design, analysis, starts)
    f, to_z, to_u = _problem(model, design, analysis, objective, tuple(bounds), p)
    sign = 1.0 if sense == "min" else -1.0
    opt = optax.lbfgs()

    def lagrangian(u, lam, rho, scale):
        value, g = f(u)
        return sign * value / scale + jnp.sum((jnp.maximum(0.0, lam + rho * g) ** 2 - lam**2) / (2 * rho))

    @jaxmbd.jit
    def step(u, state, lam, rho, scale):
        loss = lambda v: lagrangian(v, lam, rho, scale)
        value, grad = optax.value_and_grad_from_state(loss)(u, state=state)
        updates, state = opt.update(grad, state, u, value=value, grad=grad, value_fn=loss)
        return optax.apply_updates(u, updates), state, value

    evaluate = jaxmbd.jit(f)
    results = []
    from tqdm import tqdm

    for z0 in tqdm(np.atleast_2d(starts), desc="design optimisation", disable=not progress):
        u = to_u(z0)
        value0, g = evaluate(u)
        scale = max(abs(float(value0)), 1e-12)
        lam, rho, iterations = jnp.zeros_like(g), 10.0, 0
        violation = float(jnp.max(jnp.maximum(g, 0.0), initial=0.0))
        for _ in range(outer):
            state = opt.init(u)
            for _ in range(steps):
                u_new, state, _ = step(u, state, lam, rho, scale)
                iterations += 1
                if float(jnp.max(jnp.abs(u_new - u))) < 1e-10:
                    u = u_new
                    break
                u = u_new
            _, g = evaluate(u)
            new_violation = float(jnp.max(jnp.maximum(g, 0.0), initial=0.0))
            lam = jnp.maximum(0.0, lam + rho * g)
            if new_violation < tol:
                if len(g) == 0 or _complementary(g, lam, tol):
                    break
            elif new_violation > 0.5 * violation:
                rho *= 10.0
            violation = new_violation
        value, g = evaluate(u)
        results.append({"start": np.asarray(z0, float), "z": np.asarray(to_z(u)), "objective_start": float(value0),
                        "objective": float(value), "g": np.asarray(g), "iterations": iterations})
    return results


def _check_designs(model, design, analysis, starts):
    """Starts and the lower ends of the open design ranges inside the physical ranges."""
    model = analysis_model(model, analysis)
    check_physical(model, design, starts, "start")
    check_physical(model, design, [[np.nextafter(v.min, v.max) for v in design.variables]], "range min")


def _meets(values, c, rtol=0.0):
    """Mask of the values that satisfy the bound c (within rtol of its bounds)."""
    values = np.asarray(values, float)
    met = np.isfinite(values)
    if c.min is not None:
        met &= values >= c.min - rtol * abs(c.min)
    if c.max is not None:
        met &= values <= c.max + rtol * abs(c.max)
    return met


def _complementary(g, lam, tol):
    """Complementarity: every multiplier of an inactive bound is (nearly) zero."""
    return bool(jnp.all((lam <= tol) | (jnp.abs(g) < tol)))


def optimize_from_config(loaded, table, out, progress=False):
    """`[optimize]` of a sweep config: `objective` (metric), `sense`, `starts` (k best successful
    designs of DIR/sweep.csv by the objective, default 3), `p`, `steps`, `outer` and
    `[[optimize.constraint]]` (metric, min, max: one `MetricBound` each). Writes DIR/optimized.csv; returns its rows.
    Refused (`ModelError`) unless DIR/sweep.csv was written by this configuration."""
    model, design, values, analysis, metrics, _ = loaded
    config = store.sweep_config(analysis_model(model, analysis), design, values, analysis, metrics)
    store.check_recorded(out, config, "[optimize]")
    table = dict(table)
    objective, sense = table["objective"], table.get("sense", "min")
    bounds = [MetricBound(**c) for c in table.get("constraint", ())]
    sweep_table = read_table(pathlib.Path(out) / CSV_NAME)
    ok = np.flatnonzero(~RESULTS.is_failure(np.asarray(sweep_table["status"])) & np.isfinite(sweep_table[objective]))
    for c in bounds:  # start from designs that meet the bounds where there are some
        met = ok[_meets(sweep_table[c.metric][ok], c)]
        ok = met if len(met) else ok
    order = np.argsort(sweep_table[objective][ok] * (1 if sense == "min" else -1))
    rows = ok[order[: int(table.get("starts", 3))]]
    if not len(rows):
        raise ModelError("[optimize]: no successful design to start from")
    starts = np.stack([sweep_table[n][rows] for n in design.names], 1)
    results = optimize_designs(model, design, analysis, objective, starts, bounds, sense=sense,
                               p=float(table.get("p", 100.0)), steps=int(table.get("steps", 60)),
                               outer=int(table.get("outer", 8)), progress=progress)
    return write_optimized(out, model, design, analysis, metrics, rows, results, bounds)


def write_optimized(out, model, design, analysis, metrics, rows, results, bounds):
    """DIR/optimized.csv: start row, start and optimised design values, smooth objective before
    and after, the exact sweep metrics and status at the optimum, and whether every bound
    holds on the exact metrics."""
    units = metric_units(analysis_model(model, analysis), metrics)
    z = np.stack([r["z"] for r in results])
    hard, status, _ = jax.device_get(evaluator(model, design, analysis, metrics)(jnp.asarray(z)))
    names = list(units)
    header = ["start_index", *[f"{n}_start" for n in design.names], *design.names, "objective_smooth_start",
              "objective_smooth", *names, "status", "status_message", "constraints_met", "iterations"]
    lines = []
    for k, r in enumerate(results):
        met = all(bool(_meets(hard[k][names.index(c.metric)], c, 1e-9)) for c in bounds if c.metric in names)
        lines.append([int(rows[k]), *map(repr, r["start"].tolist()), *map(repr, r["z"].tolist()), repr(r["objective_start"]),
                      repr(r["objective"]), *map(repr, np.asarray(hard[k], float).tolist()), int(status[k]),
                      STATUS.get(int(status[k]), "unknown status"), met, r["iterations"]])
    write_csv(pathlib.Path(out) / OPTIMIZED_NAME, header, lines)
    return lines
