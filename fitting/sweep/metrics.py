"""The metrics of one design's solution (the columns of sweep.csv) and the sweep's own status checks.

`Metrics` chooses the columns, `metric_units` names them with their units (in the order
`design_metrics` computes them), `design_metrics` reduces one `jaxmbd.Solution` to its metric
vector over the valid samples (those before a failure), with the status after the sweep checks
(`SWEEP_RESULTS`: near-singular posture, branch jump).
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from jaxmbd import RESULTS, AngleDriver, ModelError, RelativeAngleDriver, smallest_singular_values

COORDINATES = {"x": 0, "y": 1, "phi": 2}


class SWEEP_RESULTS:
    """Status codes of the sweep's own checks, after `jaxmbd.RESULTS`' 0-5."""

    near_singular = 10
    branch_jump = 11


STATUS = {**RESULTS.messages, SWEEP_RESULTS.near_singular: "near-singular posture", SWEEP_RESULTS.branch_jump: "branch jump"}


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


def coordinate_index(model, spec):
    """(body index, axis 0|1|2) of a body coordinate "body.x|y|phi". **Raises** `ModelError`."""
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
    """Smallest singular value of Phi_q at every saved time, (ns,): a kinematic analysis' own
    estimates, else inverse iteration; the smallest exact."""
    return smallest_singular_values(model, sol.t, sol.q, sol.jacobian_sigma_min)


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


def trapezoid(y, t, valid):
    """Integral of y (ns,) over t where both ends of an interval are valid."""
    both = valid[1:] & valid[:-1]
    return jnp.sum(jnp.where(both, 0.5 * (y[1:] + y[:-1]) * jnp.diff(t), 0.0))


def design_metrics(model, sol, analysis, metrics):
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
                work = jnp.where(jnp.sum(valid) > 0, trapezoid(power, sol.t, valid), jnp.nan)
                out += [work, _masked(power, valid, "peak")]
    if metrics.joints:
        for k, n in enumerate(sol.reaction_names):
            if n not in driver_names:
                force = jnp.linalg.norm(sol.reactions[:, k, 0, :2], axis=-1)
                out += [_masked(force, valid, "peak"), _masked(force, valid, "rms")]
    if metrics.coordinate:
        body, axis = coordinate_index(model, metrics.coordinate)
        out.append(_masked(sol.q[:, body, axis], valid, "range"))
    for tr in metrics.tracking:
        body, axis = coordinate_index(model, tr.coordinate)
        td, vd = np.asarray(tr.t, float), np.asarray(tr.value, float)
        inside = valid & (sol.t >= td[0]) & (sol.t <= td[-1])
        out.append(_masked(sol.q[:, body, axis] - jnp.interp(sol.t, td, vd), inside, "rms"))
    out.append(_masked(sol.position_violation, valid, "peak"))
    if metrics.singularity:
        out.append(jnp.min(jnp.where(valid, jnp.asarray(margins), jnp.inf)))
    return jnp.stack(out), status, t_fail
