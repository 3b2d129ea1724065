"""Knee swing, output error through forward simulation: the swing phase of the knee.

The thigh's motion (hip centre and thigh angle) and the ankle angle are prescribed from the data
by spline drivers; the shank and foot swing freely about the knee under gravity and a rotational
spring-damper (the passive knee, or a passive orthosis), tau = -k (theta - theta0) - c thetadot
+ torque on the shank, theta the knee flexion. One degree of freedom, simulated with RK4 from
the measured knee angle and rate at toe-off to heel strike. The fit adjusts shank and foot mass,
centre of mass and inertia (with anthropometric priors) and the knee spring, rest angle and
damper so that the simulated knee angle tracks the measured one, on one swing; another swing of
the same trial, never seen by the fit, tells how well it predicts.

With the thigh's motion prescribed, scaling every mass property together with k, c and the
torque leaves the motion unchanged, so one swing identifies only ratios such as m d / I_knee
and k / I_knee: the priors hold the scale and the identifiability report names the rest.
"""

import dataclasses
import itertools
import os
from collections.abc import Callable, Sequence
from typing import Any

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

import jaxmbd
from jaxmbd import ModelBuilder, Spline
from jaxmbd.geometry import perpendicular, rotate
from jaxmbd.files import figure, save_figure

from ..losses import angle_tracking
from ..optimize import least_squares, minimize
from ..params import Parameter, ParameterSet, to_unconstrained
from ..result import FitResult
from .knee_swing_data import Swing, replay, rms_deg

# RK4 steps per data sample (2 ms at 100 Hz: the knee's error is below 1e-6 rad).
SUBSTEPS = 5
# RK4 with its last three stages in a loop: the fits differentiate the swing in forward mode,
# and the loop halves the step's code that XLA compiles (the default `jaxmbd fit` compiled its
# programs in 18 s instead of 27 s, its report's figures equal to 1e-7 relative).
SOLVER = jaxmbd.RK4(stage_loop=True)
# Coarse grid of the knee spring-damper searched (one point at a time) for the fit's start point:
# the swing's fit has poor local minima near a weak spring.
GRID = {"forces.knee.k": (0.5, 2.0, 5.0, 10.0, 20.0, 40.0), "forces.knee.c": (0.05, 0.3, 1.0, 3.0), "forces.knee.theta0": tuple(np.deg2rad([0.0, 20.0, 40.0, 60.0]))}
# Prior standard deviations: fraction of the anthropometric value (mass, inertia) and of the
# segment length (centre-of-mass shift).
PRIOR_SD = 0.25
COM_PRIOR_SD = 0.1


def initial_state(swing: Swing) -> tuple[np.ndarray, np.ndarray]:
    """q0, qd0 (3, 3) of thigh, shank, foot at toe-off from the measured angles and rates."""
    t0 = 0.0
    splines = {k: Spline(swing.knots, v) for k, v in (("x", swing.hip[:, 0]), ("y", swing.hip[:, 1]), ("thigh", swing.thigh_angle), ("ankle", swing.ankle))}
    (hx, hxd, _), (hy, hyd, _), (pt, ptd, _), (an, and_, _) = (tuple(float(v) for v in splines[k](t0)) for k in ("x", "y", "thigh", "ankle"))
    ps, psd = pt - float(swing.knee[0]), ptd - swing.knee_rate0
    pf, pfd = ps + an, psd + and_
    hip, hip_d = np.array([hx, hy]), np.array([hxd, hyd])
    q, qd = [], []
    origin, origin_d = hip, hip_d
    for seg, phi, rate in ((swing.thigh, pt, ptd), (swing.shank, ps, psd), (swing.foot, pf, pfd)):
        com = rotate(phi, seg.com)
        q.append([*(origin + com), phi])
        qd.append([*(origin_d + rate * perpendicular(com)), rate])
        distal = rotate(phi, seg.distal)
        origin, origin_d = origin + distal, origin_d + rate * perpendicular(distal)
    return np.array(q), np.array(qd)


def swing_model(swing: Swing, *, k: float = 1.0, c: float = 0.1, theta0: float | None = None, torque: float = 0.0) -> jaxmbd.Model:
    """The driven thigh, free shank and foot (ankle angle driven) with the knee spring-damper
    `knee` (k N m/rad, c N m s/rad, theta0 rad, default the mean measured flexion, torque N m)."""
    theta0 = float(np.mean(swing.knee)) if theta0 is None else theta0
    q0, qd0 = initial_state(swing)
    th, sh, ft = swing.thigh, swing.shank, swing.foot
    minus = lambda v: tuple(-np.asarray(v, float))
    rel = lambda a, b: tuple(np.asarray(a, float) - np.asarray(b, float))
    mb = ModelBuilder(gravity=(0.0, -9.81))
    for name, seg, q, qd in (("thigh", th, q0[0], qd0[0]), ("shank", sh, q0[1], qd0[1]), ("foot", ft, q0[2], qd0[2])):
        mb.body(name, seg.mass, seg.izz, tuple(q), tuple(qd))
    mb.revolute(("thigh", "shank"), (rel(th.distal, th.com), minus(sh.com)), name="knee_joint")
    mb.revolute(("shank", "foot"), (rel(sh.distal, sh.com), minus(ft.com)), name="ankle_joint")
    mb.coordinate_driver("thigh", "x", Spline(swing.knots, swing.hip[:, 0]), point=minus(th.com), name="hip_x")
    mb.coordinate_driver("thigh", "y", Spline(swing.knots, swing.hip[:, 1]), point=minus(th.com), name="hip_y")
    mb.angle_driver("thigh", Spline(swing.knots, swing.thigh_angle), name="thigh_angle")
    mb.relative_angle_driver(("foot", "shank"), Spline(swing.knots, swing.ankle), name="ankle_angle")
    mb.rotational_spring_damper(("thigh", "shank"), k=k, c=c, theta0=theta0, torque=torque, name="knee")
    return mb.build()


def simulate_knee(model: jaxmbd.Model, swing: Swing, substeps: int = SUBSTEPS) -> tuple[Float[Array, " n"], Int[Array, ""]]:
    """Simulated knee flexion (n,) rad at the swing's samples and the solution's status."""
    dt = swing.duration / (len(swing.time) - 1)
    sol = jaxmbd.simulate(model, swing.duration, dt / substeps, save_every=substeps, solver=SOLVER, throw=False)
    return sol.q[:, 0, 2] - sol.q[:, 1, 2], sol.status


def _axis(segment):
    """Index of the frame axis along the segment (x for marker lines, y for OpenSim frames)."""
    return int(np.argmax(np.abs(segment.distal)))


def default_parameters(swing: Swing, free: Sequence[str] | None = None, offset_torque: bool = False) -> list[Parameter]:
    """The free parameters of the swing fit: shank and foot mass, centre-of-mass shift along the
    segment and inertia (log, or a shift, with priors on the anthropometric values), knee spring
    k, rest angle theta0 and damper c (no priors); `offset_torque` adds a constant knee torque
    (then theta0 is fixed: k theta0 + torque is all that acts). `free` keeps only the named ones."""
    params = []
    for name, seg in (("shank", swing.shank), ("foot", swing.foot)):
        length = float(np.linalg.norm(seg.distal))
        params += [
            Parameter(f"bodies.{name}.mass", transform="log", unit="kg", prior=(seg.mass, PRIOR_SD * seg.mass)),
            Parameter(f"bodies.{name}.com[{_axis(seg)}]", unit="m", prior=(0.0, COM_PRIOR_SD * length), name=f"bodies.{name}.com_shift"),
            Parameter(f"bodies.{name}.inertia", transform="log", unit="kg m^2", prior=(seg.izz, PRIOR_SD * seg.izz)),
        ]
    params += [
        Parameter("forces.knee.k", transform="log", unit="N m/rad"),
        Parameter("forces.knee.c", transform="log", unit="N m s/rad"),
    ]
    params.append(Parameter("forces.knee.torque", unit="N m") if offset_torque else Parameter("forces.knee.theta0", unit="rad"))
    return select_free(params, free, "the swing problem")


def select_free(params: list[Parameter], free: Sequence[str] | None, owner: str) -> list[Parameter]:
    """The parameters whose labels are in `free` (all of them when None); an unknown label is
    a ValueError listing what `owner` (e.g. "the swing problem") has."""
    if free is None:
        return params
    known = {p.label for p in params}
    unknown = sorted(set(free) - known)
    if unknown:
        raise ValueError(f"unknown free parameters {unknown}; {owner} has {sorted(known)}")
    return [p for p in params if p.label in free]


@dataclasses.dataclass
class SwingFit:
    """The fit (`result`, a `FitResult`), its parameter set, the two swings, the simulated
    knee curves (rad) of the fitted model, the unfitted pendulum and the replay baseline, and
    the error figures (`report`, deg)."""

    result: FitResult
    params: ParameterSet
    train: Swing
    heldout: Swing
    curves: dict
    report: dict


def fit_swing(
    train: Swing,
    heldout: Swing,
    *,
    free: Sequence[str] | None = None,
    offset_torque: bool = False,
    optimizer: str = "lm",
    max_iter: int = 60,
    out: str | os.PathLike[str] | None = None,
    resume: bool = False,
    progress: bool = True,
) -> "SwingFit":
    """Fit the swing model to `train` and evaluate it on `heldout`.

    Knee-angle residuals in degrees at the training samples after toe-off, plus the priors;
    `optimizer` "lm" (Levenberg-Marquardt, default) or "adam" / "lbfgs" (optax) on 0.5 |r|^2.
    The start point is the anthropometric segments with the best knee spring-damper of a coarse
    grid (`grid_start`); the unfitted baseline is the same pendulum without spring or damper.
    """
    model = swing_model(train)
    params = ParameterSet(model, default_parameters(train, free, offset_torque))
    measured = jnp.asarray(train.knee[1:])

    def residuals(z):
        knee, _ = simulate_knee(params.apply(None, z), train)
        return jnp.concatenate([angle_tracking(knee[1:], measured), params.prior_residuals(z)])

    residuals = jaxmbd.jit(residuals)
    z0 = None if resume else grid_start(params, residuals)
    if optimizer == "lm":
        result = least_squares(residuals, params, z0=z0, max_iter=max_iter, out=out, resume=resume, progress=progress, data_rows=measured.shape[0])
    else:
        loss = lambda z: 0.5 * jnp.sum(residuals(z) ** 2)
        result = minimize(loss, params, optimizer=optimizer, steps=max_iter, residuals=residuals, z0=z0, out=out, resume=resume, progress=progress)
    report, curves = evaluate(params, result.z, train, heldout)
    return SwingFit(result, params, train, heldout, curves, report)


def grid_start(params: ParameterSet, residuals: Callable[[Float[Array, " p"]], Float[Array, " n"]]) -> Float[Array, " p"]:
    """The start vector: `params.z0` with the free knee parameters set to the best point of
    `GRID`, each evaluated with the (compiled) `residuals`."""
    names = [n for n in GRID if n in params.names]
    if not names:
        return params.z0
    index = [params.names.index(n) for n in names]
    transforms = [params.parameters[[p.label for p in params.parameters].index(n)].transform for n in names]
    best, best_z = np.inf, params.z0
    for combo in itertools.product(*(GRID[n] for n in names)):
        z = np.asarray(params.z0).copy()
        for i, transform, n, value in zip(index, transforms, names, combo):
            z[i] = to_unconstrained(transform, value, n)
        loss = float(jnp.sum(residuals(jnp.asarray(z)) ** 2))
        if loss < best:
            best, best_z = loss, jnp.asarray(z)
    return best_z


def transfer(params: ParameterSet, z: Float[ArrayLike, " p"], swing: Swing) -> jaxmbd.Model:
    """The fitted model's values on another swing's data (its drivers and initial state)."""
    return params.apply(swing_model(swing, k=1.0, c=0.1), jnp.asarray(z))


def evaluate(params: ParameterSet, z: Float[ArrayLike, " p"], train: Swing, heldout: Swing) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """Error figures (deg) of the fitted model on both swings against the baselines."""
    curves = {}
    for tag, swing in (("train", train), ("heldout", heldout)):
        fitted, status = simulate_knee(transfer(params, z, swing), swing)
        pendulum, _ = simulate_knee(swing_model(swing, k=0.0, c=0.0), swing)
        curves[tag] = {"time_s": swing.time, "elapsed_s": swing.elapsed, "measured": swing.knee, "fitted": np.asarray(fitted), "pendulum": np.asarray(pendulum)}
        curves[tag]["status"] = int(status)
    curves["heldout"]["replay"] = replay(train, heldout)
    train_err = curves["train"]["fitted"] - train.knee
    return report_figures(curves, train_err, curves["train"]["pendulum"] - train.knee), curves


def report_figures(curves: dict, train_err: Float[ArrayLike, " n"], pendulum_train_err: Float[ArrayLike, " n"]) -> dict[str, Any]:
    """The report's error figures (deg) and goals from the held-out curves (rad) and the
    training errors (rad) of the fitted model and of the unfitted pendulum."""
    h = curves["heldout"]
    err = h["fitted"] - h["measured"]
    report: dict[str, Any] = {
        "train_rmse_deg": rms_deg(train_err),
        "heldout_rmse_deg": rms_deg(err),
        "heldout_max_error_deg": float(np.rad2deg(np.max(np.abs(err)))),
        "heldout_heel_strike_error_deg": float(np.rad2deg(abs(err[-1]))),
        "pendulum_train_rmse_deg": rms_deg(pendulum_train_err),
        "pendulum_heldout_rmse_deg": rms_deg(h["pendulum"] - h["measured"]),
        "replay_heldout_rmse_deg": rms_deg(h["replay"] - h["measured"]),
    }
    report["goals"] = {
        "train_rmse_le_1deg": report["train_rmse_deg"] <= 1.0,
        "heldout_rmse_le_2.5deg": report["heldout_rmse_deg"] <= 2.5,
        "heldout_max_and_heel_strike_error_le_5deg": max(report["heldout_max_error_deg"], report["heldout_heel_strike_error_deg"]) <= 5.0,
        "2x_better_than_pendulum": 2.0 * report["heldout_rmse_deg"] <= report["pendulum_heldout_rmse_deg"],
        "no_worse_than_replay": report["heldout_rmse_deg"] <= report["replay_heldout_rmse_deg"],
    }
    return report


def plot_swings(fit: SwingFit, path: str | os.PathLike[str]) -> None:
    """Measured against fitted knee angle on both swings, with the baselines (PNG, written
    atomically). Drawn on a `matplotlib.figure.Figure`, not pyplot: the caller's backend is left
    as it is."""
    fig, axes = figure((10, 4), 1, 2, sharey=True)
    for ax, tag in zip(axes, ("train", "heldout")):
        c = fit.curves[tag]
        t = c["elapsed_s"]
        ax.plot(t, np.rad2deg(c["measured"]), "k.", label="measured")
        ax.plot(t, np.rad2deg(c["fitted"]), "C0-", label="fitted model")
        ax.plot(t, np.rad2deg(c["pendulum"]), "C3--", label="unfitted pendulum")
        if "replay" in c:
            ax.plot(t, np.rad2deg(c["replay"]), "C2:", label="replay of the training swing")
        rmse = fit.report["train_rmse_deg" if tag == "train" else "heldout_rmse_deg"]
        ax.set_title(f"{'training' if tag == 'train' else 'held-out'} swing: RMSE {rmse:.2f} deg", fontsize=9)
        ax.set_xlabel("time from toe-off (s)")
    axes[0].set_ylabel("knee flexion (deg)")
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
