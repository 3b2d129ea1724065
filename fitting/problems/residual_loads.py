"""Residual loads, equation error: fit segment masses, centres of mass and inertias of the 7-body
gait model (`jaxmbd.biomech.gait7`) so that the pelvis residual forces and moment of a trial's
inverse dynamics fall, as OpenSim's RRA and AddBiomechanics adjust a scaled model.

The measured motion drives the model (`jaxmbd.biomech.gait7_trial.trial_model`: IK coordinates filtered at
6 Hz, the moving knee centre, the measured ground reactions on the feet); the reactions of the
pelvis drivers `pelvis_tx`, `pelvis_ty`, `pelvis_tilt` are the residuals (N, N, N m about the
pelvis origin, OpenSim's signs). They are a differentiable function of the free parameters:
`ParameterSet.apply` puts them in the model, then `jaxmbd.inverse_dynamics` along the motion
(masses, inertias and centres of mass leave the joint motion as it is; a centre-of-mass shift
moves the body coordinates in closed form) or, for any parameter, a new `jaxmbd.kinematics`
(implicit-function gradients of the position solve) gives them (`residual_model`).

The least-squares vector (`residual_vector`) stacks

- the residuals of each component divided by its scale and by sqrt(ns), so that an RMS residual
  of one scale costs as much as a parameter one prior standard deviation away; defaults 1 % of
  body weight for the forces (N) and 1 % of body weight times 1 m for the moment (N m);
- the weighed total mass as a measurement, (sum of masses - total) / `mass_tol` (0.01 kg);
- the anthropometric priors (the .osim values): mass sd 10 %, inertia sd 20 %, centre-of-mass
  shift sd 10 % of the distance from the proximal joint to the centre of mass (the papers give
  none; all are parameters).

With only the pelvis residuals measured, a child segment's mass trades exactly against its
parent's mass, centre of mass and inertia (the child's mass acts at the joint like a point mass
on the parent), so when those are all free the data alone cannot separate them: the priors do,
and the fit's identifiability report (from the data rows alone) names those combinations.

Two simplifications, both from `jaxmbd.biomech.gait7_trial`: the torso is welded to the pelvis at the mean
lumbar angle and its measured lumbar motion enters as a fixed correction of the residuals
computed with the prior torso; the ground reactions are fixed data.
"""

import dataclasses
import json
import math
import os
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import jax.numpy as jnp
import numpy as np
import numpy.typing as npt
from jaxtyping import Array, ArrayLike, Float
from jaxmbd.fitting import FitResult, Parameter, ParameterSet, least_squares

from jaxmbd import Model, inverse_dynamics, kinematics
from jaxmbd.biomech import gait7_trial
from jaxmbd.biomech.gait7 import BODIES, COORDINATES, Gait7Segments, pose
from jaxmbd.files import write_atomic

PELVIS = ("pelvis_tx", "pelvis_ty", "pelvis_tilt")
COLUMNS = ("pelvis_tx_force", "pelvis_ty_force", "pelvis_tilt_moment")
UNITS = ("N", "N", "N m")
QUANTITIES = ("mass", "com_x", "com_y", "inertia")
SEGMENTS = {"hat": ("hat",), "thigh": ("thigh_r", "thigh_l"), "shank": ("shank_r", "shank_l"), "foot": ("foot_r", "foot_l")}
# every body's mass, centre of mass (x, y in its frame) and inertia: 28 parameters
DEFAULT_FREE = tuple(f"{b}.{q}" for b in BODIES for q in QUANTITIES)


@dataclasses.dataclass(frozen=True)
class ResidualProblem:
    """A driven gait7 model and its motion at the prior (.osim) parameters.

    `model`: zero-dof model with the prior segments; `time` (ns,) s, evenly spaced; `q`, `qd`,
    `qdd` (ns, 7, 3) its kinematic analysis; `offset` (ns, 3) N, N, N m added to the driver
    reactions (the torso's lumbar-motion correction, or zeros); `total_mass` kg (weighed);
    `arms` {body: m} distance from the segment's proximal joint (the hip for the HAT) to its
    prior centre of mass, the yardstick of centre-of-mass shifts."""

    model: Model
    time: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    offset: np.ndarray
    total_mass: float
    arms: dict

    @property
    def body_weight(self) -> float:
        return self.total_mass * float(np.linalg.norm(np.asarray(self.model.gravity)))


def make_problem(
    model: Model,
    t0: float,
    dt: float,
    nsteps: int,
    q_guess: Float[ArrayLike, "nbody 3"],
    *,
    offset: npt.ArrayLike | None = None,
    total_mass: float | None = None,
    arms: Mapping[str, float] | None = None,
) -> ResidualProblem:
    """A `ResidualProblem` from a driven model on t0 + k dt, k = 0..nsteps (s), by
    `jaxmbd.kinematics` from `q_guess` (7, 3). Defaults: zero offset, the model's total mass,
    arms of 1 m."""
    sol = kinematics(model, t0 + nsteps * dt, dt, t0=t0, q_guess=q_guess)
    ns = nsteps + 1
    offset = np.zeros((ns, 3)) if offset is None else np.asarray(offset, float)
    total_mass = float(np.sum(model.mass)) if total_mass is None else float(total_mass)
    arms = {b: 1.0 for b in model.body_names} if arms is None else dict(arms)
    return ResidualProblem(model, np.asarray(sol.t), np.asarray(sol.q), np.asarray(sol.qd), np.asarray(sol.qdd), offset, total_mass, arms)


def segment_arms(segments: Gait7Segments) -> dict[str, float]:
    """{body: m} distance from each segment's proximal joint to its centre of mass."""
    arm = {"hat": float(np.linalg.norm(np.subtract(segments.hat.com, segments.hat.distal)))}
    for seg in ("thigh", "shank", "foot"):
        for body in SEGMENTS[seg]:
            arm[body] = float(np.linalg.norm(getattr(segments, seg).com))
    return arm


def residual_problem(
    ik: str | os.PathLike[str],
    grf: str | os.PathLike[str],
    osim: str | os.PathLike[str],
    t0: float = 0.618,
    t1: float = 1.853,
    *,
    cutoff: float = 6.0,
    order: int = 4,
    moving_knee: bool = True,
    moving_torso: bool = True,
) -> ResidualProblem:
    """The `ResidualProblem` of a trial over [t0, t1] s at the IK sample times inside it: IK
    .mot, GRF .mot and .osim paths as `jaxmbd.biomech.gait7_trial.inverse_dynamics_trial`, whose residuals at
    the prior parameters it reproduces."""
    model, knots, coords, segments, extra = gait7_trial.trial_model(
        ik, grf, osim, cutoff=cutoff, order=order, window=(t0, t1), moving_knee=moving_knee
    )
    dt = float(np.mean(np.diff(knots)))
    k0 = math.ceil((t0 - knots[0]) / dt - 1e-9)
    k1 = math.floor((t1 - knots[0]) / dt + 1e-9)
    start = float(knots[0] + k0 * dt)
    times = start + dt * np.arange(k1 - k0 + 1)
    o = extra["osim"]
    offset = gait7_trial._torso_correction(o, extra["knots"], extra["filt"], extra["lumbar"], times, o.gravity) if moving_torso else None
    q_guess = pose(segments, dict(zip(COORDINATES, coords[k0])))
    return make_problem(model, start, dt, k1 - k0, q_guess, offset=offset, total_mass=o.total_mass, arms=segment_arms(segments))


def _pelvis_columns(model):
    names = [n for g in model.drivers for n in g.names]
    return np.asarray([names.index(c) for c in PELVIS])


def pelvis_residuals(problem: ResidualProblem, model: Model, com_shift: Float[ArrayLike, "nbody 2"] | None = None) -> Float[Array, "ns 3"]:
    """Pelvis residuals (ns, 3) [tx force N, ty force N, tilt moment N m] by
    `jaxmbd.inverse_dynamics` along the problem's motion, for `model`: the problem's model
    with other masses and inertias and its centres of mass moved by `com_shift` (nbody, 2) m
    (body frames; default none). A centre-of-mass shift d leaves the joints where they are and
    moves the body's coordinates to r + A d, with rates w perp(A d) and a perp(A d) - w^2 A d."""
    q, qd, qdd = (jnp.asarray(x) for x in (problem.q, problem.qd, problem.qdd))
    if com_shift is not None:
        c, s = jnp.cos(q[..., 2]), jnp.sin(q[..., 2])
        d = jnp.asarray(com_shift)
        dx, dy = d[None, :, 0], d[None, :, 1]
        arm = jnp.stack([c * dx - s * dy, s * dx + c * dy], axis=-1)  # (ns, nbody, 2)
        perp = jnp.stack([-arm[..., 1], arm[..., 0]], axis=-1)
        w, a = qd[..., 2:3], qdd[..., 2:3]
        pad = lambda v: jnp.concatenate([v, jnp.zeros(v.shape[:-1] + (1,))], axis=-1)
        q, qd, qdd = q + pad(arm), qd + pad(w * perp), qdd + pad(a * perp - w**2 * arm)
    out = inverse_dynamics(model, jnp.asarray(problem.time), q, qd, qdd)
    return out["driver_reactions"][:, _pelvis_columns(model)] + problem.offset


def pelvis_residuals_kinematics(problem: ResidualProblem, model: Model) -> Float[Array, "ns 3"]:
    """Pelvis residuals (ns, 3) of any variant of the problem's model (joint geometry too) by a
    new kinematic analysis (`jaxmbd.kinematics`, implicit-function gradients); slower to compile."""
    t = problem.time
    dt = float(t[1] - t[0])
    sol = kinematics(model, float(t[-1]), dt, t0=float(t[0]), q_guess=problem.q[0], throw=False)
    return sol.driver_reactions[:, _pelvis_columns(model)] + problem.offset


def com_shifts(params: ParameterSet, z: Float[Array, " p"], body_names: Sequence[str]) -> Float[Array, "nbody 2"]:
    """(nbody, 2) centre-of-mass shifts m from the "body.com_x" / "body.com_y" values at z (0 where not free)."""
    values = params.values(z)
    zero = jnp.zeros(())
    return jnp.stack([jnp.stack([values.get(f"{b}.com_{c}", zero) for c in "xy"]) for b in body_names])


def residual_model(problem: ResidualProblem, params: ParameterSet, method: str = "inverse") -> Callable[[Float[Array, " p"]], Float[Array, "ns 3"]]:
    """z -> pelvis residuals (ns, 3) of `params.apply(None, z)`: "inverse" (default, exact for
    mass, inertia and centre-of-mass parameters) or "kinematics" (any parameter)."""
    if method == "inverse":
        return lambda z: pelvis_residuals(problem, params.apply(None, z), com_shifts(params, z, problem.model.body_names))
    if method == "kinematics":
        return lambda z: pelvis_residuals_kinematics(problem, params.apply(None, z))
    raise ValueError(f"method must be 'inverse' or 'kinematics', got {method!r}")


def expand_free(free: Sequence[str]) -> tuple[tuple[str, str], ...]:
    """Entries "body.quantity" or "segment.quantity" (segment hat, thigh, shank or foot: both
    sides) as a tuple of (body, quantity)."""
    out = []
    for entry in free:
        name, _, quantity = entry.partition(".")
        if quantity not in QUANTITIES:
            raise ValueError(f"free parameter {entry!r}: quantity must be one of {QUANTITIES}")
        bodies = SEGMENTS.get(name, (name,) if name in BODIES else None)
        if bodies is None:
            raise ValueError(f"free parameter {entry!r}: no body or segment {name!r}; use {BODIES} or {tuple(SEGMENTS)}")
        out.extend((b, quantity) for b in bodies if (b, quantity) not in out)
    return tuple(out)


def segment_parameters(
    problem: ResidualProblem,
    free: Sequence[str] = DEFAULT_FREE,
    *,
    priors: bool = True,
    mass_sd: float = 0.10,
    inertia_sd: float = 0.20,
    com_sd: float = 0.10,
    com_bound: float = 0.5,
    initial: Mapping[str, float] | None = None,
) -> list[Parameter]:
    """`Parameter`s named "body.quantity" for `free` (see `expand_free`) of the problem's model:
    masses and inertias (log transform; prior: the model's value, sd `mass_sd`, `inertia_sd` of
    it), centre-of-mass shifts com_x, com_y in the body frame (box +-`com_bound`, prior 0 with
    sd `com_sd`, both as fractions of the body's arm, `ResidualProblem.arms`).
    `initial`: optional {name: physical start value}."""
    model, initial = problem.model, initial or {}
    params = []
    for body, quantity in expand_free(free):
        name = f"{body}.{quantity}"
        row = model.body_names.index(body)
        if quantity in ("mass", "inertia"):
            value = float(getattr(model, quantity)[row])
            sd = mass_sd if quantity == "mass" else inertia_sd
            prior = (value, sd * value) if priors else None
            unit = "kg" if quantity == "mass" else "kg m^2"
            params.append(Parameter(f"bodies.{body}.{quantity}", transform="log", initial=initial.get(name), unit=unit, prior=prior, name=name))
        else:
            arm = problem.arms[body]
            path = f"bodies.{body}.com[{'xy'.index(quantity[-1])}]"
            prior = (0.0, com_sd * arm) if priors else None
            box = ("box", -com_bound * arm, com_bound * arm)
            params.append(Parameter(path, transform=box, initial=initial.get(name), unit="m", prior=prior, name=name))
    return params


def residual_scales(problem: ResidualProblem, force_scale: float | None = None, moment_scale: float | None = None) -> np.ndarray:
    """(3,) scales of [tx, ty, tilt]: defaults 1 % of body weight (N) and 1 % of body weight x 1 m (N m)."""
    bw = problem.body_weight
    f = 0.01 * bw if force_scale is None else float(force_scale)
    m = 0.01 * bw if moment_scale is None else float(moment_scale)
    return np.array([f, f, m])


def data_residuals(
    problem: ResidualProblem, params: ParameterSet, scales: npt.ArrayLike, method: str = "inverse"
) -> Callable[[Float[Array, " p"]], Float[Array, " n"]]:
    """z -> (3 ns,): the pelvis residuals divided by `scales` (3,) and sqrt(ns), flattened."""
    weight = 1.0 / (np.asarray(scales) * math.sqrt(len(problem.time)))
    residuals = residual_model(problem, params, method)
    return lambda z: (residuals(z) * weight[None, :]).reshape(-1)


def residual_vector(
    problem: ResidualProblem, params: ParameterSet, scales: npt.ArrayLike, mass_tol: float = 0.01, method: str = "inverse"
) -> Callable[[Float[Array, " p"]], Float[Array, " n"]]:
    """z -> least-squares vector (3 ns + 1 + nprior,): `data_residuals`, the weighed total mass
    as a measurement (sum of masses - total) / `mass_tol` kg, then the priors."""
    data = data_residuals(problem, params, scales, method)

    def fn(z):
        mass = (jnp.sum(params.apply(None, z).mass) - problem.total_mass) / mass_tol
        return jnp.concatenate([data(z), mass[None], params.prior_residuals(z)])

    return fn


def _summary(r):
    r = np.asarray(r)
    return {"rms": float(np.sqrt(np.mean(r**2))), "peak": float(np.max(np.abs(r)))}


def residual_report(
    problem: ResidualProblem, params: ParameterSet, result: FitResult, before: Float[Array, "ns 3"] | Float[np.ndarray, "ns 3"], after: Float[Array, "ns 3"] | Float[np.ndarray, "ns 3"]
) -> dict:
    """JSON-ready dict: residuals before/after (RMS, peak, change %), each segment's mass,
    inertia and centre-of-mass shift against its prior (shift also as % of its arm), the
    fit's status and identifiability warnings, and the residual `curves`. `before`, `after`
    (ns, 3) residuals at the prior and fitted parameters."""
    fitted, prior = params.apply(None, jnp.asarray(result.z)), params.model
    report = {"window_s": [float(problem.time[0]), float(problem.time[-1])], "samples": len(problem.time)}
    report["status"], report["message"], report["iterations"] = result.status, result.message, len(result.history)
    report["total_mass_kg"] = {"weighed": problem.total_mass, "fitted": float(jnp.sum(fitted.mass))}
    report["residuals"] = {}
    for k, (col, unit) in enumerate(zip(COLUMNS, UNITS)):
        b, a = _summary(before[:, k]), _summary(after[:, k])
        report["residuals"][col] = {
            "unit": unit, "before_rms": b["rms"], "after_rms": a["rms"], "before_peak": b["peak"], "after_peak": a["peak"],
            "rms_change_percent": 100.0 * (a["rms"] / b["rms"] - 1.0), "peak_change_percent": 100.0 * (a["peak"] / b["peak"] - 1.0),
        }  # fmt: skip
    segments = {}
    for row, body in enumerate(prior.body_names):
        shift = np.array([float(result.values.get(f"{body}.com_{c}", 0.0)) for c in "xy"])
        m0, m1 = float(prior.mass[row]), float(fitted.mass[row])
        i0, i1 = float(prior.inertia[row]), float(fitted.inertia[row])
        segments[body] = {
            "mass_prior_kg": m0, "mass_fitted_kg": m1, "mass_change_percent": 100.0 * (m1 / m0 - 1.0),
            "inertia_prior_kg_m2": i0, "inertia_fitted_kg_m2": i1, "inertia_change_percent": 100.0 * (i1 / i0 - 1.0),
            "com_shift_m": shift.tolist(), "com_shift_percent_of_arm": 100.0 * float(np.linalg.norm(shift)) / problem.arms[body],
        }  # fmt: skip
    report["segments"] = segments
    report["identifiability"] = list(result.identifiability)
    report["curves"] = {
        "time_s": np.asarray(problem.time).tolist(),
        "before": {c: np.asarray(before[:, k]).tolist() for k, c in enumerate(COLUMNS)},
        "after": {c: np.asarray(after[:, k]).tolist() for k, c in enumerate(COLUMNS)},
    }
    return report


def fit_problem(problem: ResidualProblem, free: Sequence[str] = DEFAULT_FREE, *, priors: bool = True, prior_weight: float = 1.0,
                initial: Mapping[str, float] | None = None, force_scale: float | None = None, moment_scale: float | None = None,
                mass_tol: float = 0.01, method: str = "inverse", max_iter: int = 100, tol: float = 1e-8, out: str | os.PathLike[str] | None = None,
                resume: bool = False, progress: bool = True, **prior_options: float) -> tuple[FitResult, dict]:  # fmt: skip
    """Fit `free` parameters of a `ResidualProblem` by Levenberg-Marquardt
    (`jaxmbd.fitting.least_squares`), starting from `initial` (default the priors).
    `prior_options`: `mass_sd`, `inertia_sd`, `com_sd`, `com_bound` of `segment_parameters`;
    `method` of `residual_model`; `out`, `resume`: checkpoints as in `least_squares`. Returns
    (FitResult, `residual_report` dict)."""
    parameters = segment_parameters(problem, free, priors=priors, initial=initial, **prior_options)
    params = ParameterSet(problem.model, parameters, prior_weight=prior_weight)
    scales = residual_scales(problem, force_scale, moment_scale)
    residuals = residual_vector(problem, params, scales, mass_tol, method)
    rows = 3 * len(problem.time)  # identifiability from the pelvis residuals alone
    # each residual component (tx, ty, tilt: rows interleaved) its own variance in the errors;
    # the total-mass row and the priors with tx's
    extra = rows + np.arange(1 + params.nprior)
    groups = [np.r_[np.arange(0, rows, 3), extra], np.arange(1, rows, 3), np.arange(2, rows, 3)]
    result = least_squares(residuals, params, max_iter=max_iter, tol=tol, out=out, resume=resume, progress=progress, data_rows=rows,
                           groups=groups)  # fmt: skip
    before = np.asarray(pelvis_residuals(problem, problem.model))
    after = np.asarray(residual_model(problem, params)(jnp.asarray(result.z)))
    report = residual_report(problem, params, result, before, after)
    return result, report


def fit_residuals(
    ik: str | os.PathLike[str],
    grf: str | os.PathLike[str],
    osim: str | os.PathLike[str],
    t0: float = 0.618,
    t1: float = 1.853,
    *,
    free: Sequence[str] = DEFAULT_FREE,
    out: str | os.PathLike[str] | None = None,
    resume: bool = False,
    progress: bool = True,
    **options: Any,
) -> tuple[FitResult, dict]:
    """The residual-loads fit on a trial: IK .mot, GRF .mot and .osim paths, window [t0, t1] s (default the
    right stride of OpenSim's subject01 walk). `free`: "body.quantity" or "segment.quantity"
    entries (quantities mass, com_x, com_y, inertia), default all 28. `out`: folder for the
    checkpoints, the `FitResult` files and `residual_report.json`; `resume` continues from its
    checkpoint. `options` go to `fit_problem`. Returns (FitResult, report dict)."""
    problem = residual_problem(ik, grf, osim, t0, t1)
    result, report = fit_problem(problem, free, out=out, resume=resume, progress=progress, **options)
    if out is not None:
        result.write(out)
        write_atomic(os.path.join(out, "residual_report.json"), json.dumps(report, indent=2))
    return result, report
