"""Knee angles in swing and ground reactions in stance fitted with one parameter vector.

A stride here runs from heel strike to the next heel strike of one foot: its stance (heel strike
to toe-off, `foot_contact.Stance`) and the swing that follows (toe-off to heel strike,
`knee_swing_data.Swing`). The fit takes one training stride and reports on a held-out one:

- swing: the swing model class of `knee_swing_models` (default "passive": linear spring-damper,
  double-exponential joint limits, rest angle moved by the thigh and ankle angles; shank and foot
  mass, centre of mass and inertia with anthropometric priors), forward-simulated from the
  measured knee angle and rate at toe-off with the measured thigh and ankle motion as inputs;
  output error, the knee-angle error (deg) at every sample;
- stance: `foot_contact`'s contact spheres on the measured foot motion (positions, stiffnesses,
  the shared force-law terms, ground height); output error, the vertical and AP force error
  divided by body weight and sqrt(samples).

The residual vector is [knee rows * `KNEE_WEIGHT`, GRF rows * `GRF_WEIGHT`, swing priors, contact
priors]; with both weights 1 each block keeps the balance of data and priors of its own problem.
With the foot's motion prescribed in stance, the contact forces depend on no segment inertia,
and the swing depends on no contact term: the Jacobian is block diagonal, the parameter
correlations between the blocks are zero, and the optimum is the one the two problems reach
apart. The Jacobian is assembled from the two blocks (`least_squares(jacobian=...)`), so neither
block's derivatives are pushed through the other, and Levenberg-Marquardt runs the blocks with
their own damping and stop tests (`least_squares(blocks=...)`), so that each takes the path of
its problem fitted alone instead of a step scaled by the other block's progress, and the
standard errors, correlations and identifiability are each block's own (its residual variance
from its own rows), as in its problem fitted alone. The held-out stance is first levelled to the
training one from its kinematics alone (`foot_contact.level`); the held-out swing is simulated
with its own drivers and initial state.
"""

import dataclasses
import os
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

import jaxmbd
from jaxmbd.biomech import csu_leg

from ..optimize import Block, least_squares, resumable
from ..params import ParameterSet, concatenated
from ..result import FitResult
from . import foot_contact, knee_swing, knee_swing_data, knee_swing_models
from .foot_contact import Stance
from .knee_swing_data import Swing

#: Weights of the knee rows (per deg of error) and the GRF rows (per body weight / sqrt(samples)).
KNEE_WEIGHT = 1.0
GRF_WEIGHT = 1.0
#: How far (s) a swing's toe-off may lie from its stance's toe-off to make one stride.
EVENT_TOLERANCE = 0.02


@dataclasses.dataclass(frozen=True)
class Stride:
    """One gait cycle of one foot: its `stance` and the `swing` after (or before) it."""

    stance: Stance
    swing: Swing

    @property
    def label(self) -> str:
        start, stop = min(self.stance.heel_strike, self.swing.time[0]), max(self.stance.toe_off, self.swing.time[-1])
        return f"{self.stance.side} stride {start:.3f}-{stop:.3f} s"

    def window(self) -> dict[str, Any]:
        """The stride's events (s) for the report."""
        return {"side": self.stance.side, "heel_strike_s": self.stance.heel_strike, "toe_off_s": self.stance.toe_off,
                "swing_s": [float(self.swing.time[0]), float(self.swing.time[-1])], "swing": self.swing.label}  # fmt: skip


def pair(stances: Sequence[Stance], swing_windows: Sequence[tuple[float, float]]) -> list[tuple[Stance, tuple[float, float]]]:
    """Each stance with the swing window (toe-off, heel strike) s that starts at its toe-off,
    else the one that ends at its heel strike (events within `EVENT_TOLERANCE`): one gait cycle
    of one foot either way. Stances with neither are left out."""
    out = []
    for s in stances:
        after = [w for w in swing_windows if abs(w[0] - s.toe_off) <= EVENT_TOLERANCE]
        before = [w for w in swing_windows if abs(w[1] - s.heel_strike) <= EVENT_TOLERANCE]
        if after or before:
            out.append((s, (after or before)[0]))
    return out


def csu_strides(trial: Any = None, mass: float = csu_leg.MASS) -> list[Stride]:
    """The strides of a CSU trial (path, loaded `PlanarGaitTrial` or None for the embedded one):
    its complete stances (`foot_contact.csu_stances`) each with its swing (`knee_swing_data.csu_swings`)."""
    trial = csu_leg.load_trial(trial) if trial is None or isinstance(trial, (str, os.PathLike)) else trial
    pairs = pair(foot_contact.csu_stances(trial, mass), knee_swing_data.csu_swing_windows(trial))
    swings = knee_swing_data.csu_swings(trial, [w for _, w in pairs], mass=mass) if pairs else []
    return [Stride(s, w) for (s, _), w in zip(pairs, swings)]


def opensim_strides(
    ik: str | os.PathLike[str], grf: str | os.PathLike[str], osim: str | os.PathLike[str], *, in_degrees: bool | None = None,
    mass: float | None = None, external_loads: str | os.PathLike[str] | None = None,
) -> dict[str, list[Stride]]:  # fmt: skip
    """The strides of both feet of an OpenSim trial {"r": [...], "l": [...]}: each foot's complete
    stances (`foot_contact.opensim_stances`, feet mapped by `external_loads` when given) with their
    swings (`knee_swing_data.opensim_swings`, windows from the same ground reactions); `mass` kg
    scales the segments and sets the body weight."""
    stances = foot_contact.opensim_stances(ik, grf, osim, in_degrees=in_degrees, external_loads=external_loads)
    out = {}
    for side, found in stances.items():
        found = found if mass is None else [foot_contact.with_body_mass(s, mass) for s in found]
        trial = knee_swing_data.opensim_trial(ik, osim, side, in_degrees=in_degrees, mass=mass)
        windows, _ = knee_swing_data.opensim_swing_windows(trial, grf)
        pairs = pair(found, windows)
        swings = knee_swing_data.opensim_swings(trial, [w for _, w in pairs]) if pairs else []
        out[side] = [Stride(s, w) for (s, _), w in zip(pairs, swings)]
    return out


@dataclasses.dataclass
class JointFit:
    """The fit (`result` over `params`, the concatenation of `swing_params` and
    `contact_params`), the fitted swing (`swing`, a `MultiSwingFit` on the training swing) and
    foot (`foot`), both strides, the curves and the report figures."""

    result: FitResult
    params: ParameterSet
    swing: knee_swing_models.MultiSwingFit
    foot: Any
    train: Stride
    heldout: Stride
    curves: dict
    report: dict


def swing_block(train: Swing, heldout: Swing, model_class: knee_swing_models.SwingModelClass,
                free: Sequence[str] | None) -> tuple[list[Swing], Any, ParameterSet, Any, tuple, int]:  # fmt: skip
    """The swing block of a joint fit: (the two swings padded to one length, the training swing's
    `References`, the `ParameterSet` of `model_class` (`free`: its names to keep, None for all),
    the compiled `Program`, its arguments for the training swing, and the number of knee rows)."""
    swings = knee_swing_models.padded([train, heldout])
    refs = knee_swing_models.References.of(swings[:1])
    model = knee_swing_models.class_model(swings[0], model_class, refs)
    params = ParameterSet(model, knee_swing_models.class_parameters(swings[0], model_class, free))
    nsamples = max(len(s.time) for s in swings)
    prog = knee_swing_models.program(params, nsamples, swings[0].duration / (len(swings[0].time) - 1))
    args = (knee_swing_models.stack_models([model]), *knee_swing_models.measured_knees(swings[:1], nsamples))
    return swings, refs, params, prog, args, nsamples - 1


def fit_joint(
    train: Stride,
    heldout: Stride,
    *,
    model_class: knee_swing_models.SwingModelClass = knee_swing_models.MODEL_CLASSES["passive"],
    friction: str = foot_contact.FRICTION,
    free: Sequence[str] | None = None,
    max_iter: int = 60,
    out: str | os.PathLike[str] | None = None,
    resume: bool = False,
    progress: bool = True,
) -> JointFit:
    """Fit the swing model class and the foot contacts to `train`'s knee angles and GRF with one
    parameter vector (Levenberg-Marquardt), and evaluate both on `heldout`.

    The swing block starts from `knee_swing.grid_start`; the contact block from each of
    `foot_contact.STARTS` in turn (one fit each, checkpoints in `out`/start-<i>), and the fit of
    lowest training cost is kept. `friction`: the contacts' friction law ("bristle" or "tanh",
    as `foot_contact.fit_grf`). `free` names swing parameters to keep free (default all)."""
    swings, refs, swing_params, prog, swing_args, knee_rows = swing_block(train.swing, heldout.swing, model_class, free)
    swing_residuals = lambda zs: prog.residuals(zs, *swing_args)
    zs0 = None
    best, built = None, None
    for i, overrides in enumerate(foot_contact.STARTS):
        foot, touch = foot_contact.foot_model(train.stance, friction=friction, start=overrides)
        contact_params = ParameterSet(foot, foot_contact.default_parameters(foot, touch))
        spec = [(p.label, str(p.transform), p.prior) for p in contact_params.parameters]
        if built is None or built[0] != spec:  # the starts differ in start values only: one compiled program serves them all
            built = (spec, contact_params, concatenated(swing_params, contact_params),
                     *joint_residuals(swing_residuals, knee_rows, contact_params, train.stance))  # fmt: skip
        _, base, joint, residuals, jacobian = built
        folder = None if out is None else foot_contact.start_folder(out, i)
        again = resumable(folder, resume)  # killed before this start's first checkpoint: from its start
        if not again and zs0 is None:
            zs0 = knee_swing.grid_start(swing_params, swing_residuals)
        z0 = None if again else jnp.concatenate([jnp.asarray(zs0), contact_params.z0])
        grf_rows = 2 * train.stance.time.shape[0]
        swing, contact = blocks(swing_params, contact_params, knee_rows, grf_rows)
        result = least_squares(residuals, joint, z0=z0, max_iter=max_iter, out=folder, resume=again, progress=progress,
                               jacobian=jacobian, data_rows=knee_rows + grf_rows, blocks=(swing, contact),
                               groups=groups(swing, contact, knee_rows, grf_rows))  # fmt: skip
        cost = float(np.sum(np.asarray(result.residuals) ** 2))
        if best is None or cost < best[0]:
            best = (cost, result, joint, base)
    assert best is not None
    _, result, joint, contact_params = best
    split = len(swing_params)
    z = np.asarray(result.z)
    swing_fit = knee_swing_models.MultiSwingFit(block_result(result, swing_params, z[:split]), swing_params, model_class, refs, tuple(swings[:1]), prog)
    foot = contact_params.apply(None, jnp.asarray(z[split:]))
    curves, report = evaluate(swing_fit, foot, dataclasses.replace(train, swing=swings[0]), dataclasses.replace(heldout, swing=swings[1]))
    return JointFit(result, joint, swing_fit, foot, train, heldout, curves, report)


def blocks(swing_params: ParameterSet, contact_params: ParameterSet, knee_rows: int, grf_rows: int) -> tuple[Block, Block]:
    """The swing and contact `Block`s of the joint residual vector [knee rows, GRF rows, swing
    priors, contact priors] over z = [swing, contact]: with their own Levenberg-Marquardt damping
    and stop test, each block takes the path of its problem fitted alone."""
    swing_priors, contact_priors = swing_params.nprior, contact_params.nprior
    split = len(swing_params.z0)
    prior0 = knee_rows + grf_rows
    swing = Block("swing", [*range(knee_rows), *range(prior0, prior0 + swing_priors)], range(split))
    contact = Block("contact", [*range(knee_rows, prior0), *range(prior0 + swing_priors, prior0 + swing_priors + contact_priors)],
                    range(split, split + len(contact_params.z0)))  # fmt: skip
    return swing, contact


def groups(swing: Block, contact: Block, knee_rows: int, grf_rows: int) -> list[np.ndarray]:
    """The rows of each signal for the standard errors: the swing block's, the contact block's
    vertical GRF rows with its priors, and its anterior-posterior GRF rows."""
    _, ap = foot_contact.grf_groups(grf_rows // 2, knee_rows)
    return [np.asarray(swing.rows, int), np.setdiff1d(np.asarray(contact.rows, int), ap), ap]


def joint_residuals(
    swing_residuals: Callable[[jax.Array], jax.Array], knee_rows: int, contact_params: ParameterSet, stance: Stance
) -> tuple[Callable[[jax.Array], jax.Array], Callable[[jax.Array], jax.Array]]:
    """The compiled joint residuals z -> [knee rows * KNEE_WEIGHT, GRF rows * GRF_WEIGHT, swing
    priors, contact priors] and their Jacobian assembled from the two blocks."""
    split = len(contact_params.z0)

    def blocks(z):
        zs, zc = z[:-split], z[-split:]
        grf = foot_contact.grf_residuals(contact_params.apply(None, zc), stance)
        return swing_residuals(zs), grf, contact_params.prior_residuals(zc)

    def residuals(z):
        knee, grf, contact_prior = blocks(z)
        return jnp.concatenate([KNEE_WEIGHT * knee[:knee_rows], GRF_WEIGHT * grf, knee[knee_rows:], contact_prior])

    def jacobian(z):
        zs, zc = z[:-split], z[-split:]
        js = jax.jacfwd(lambda a: blocks(jnp.concatenate([a, zc]))[0])(zs)
        jg, jp = jax.jacfwd(lambda b: blocks(jnp.concatenate([zs, b]))[1:])(zc)
        ns, nc = zs.shape[0], zc.shape[0]
        zero = jnp.zeros
        return jnp.concatenate([
            jnp.concatenate([KNEE_WEIGHT * js[:knee_rows], zero((knee_rows, nc))], 1),
            jnp.concatenate([zero((jg.shape[0], ns)), GRF_WEIGHT * jg], 1),
            jnp.concatenate([js[knee_rows:], zero((js.shape[0] - knee_rows, nc))], 1),
            jnp.concatenate([zero((jp.shape[0], ns)), jp], 1),
        ])  # fmt: skip

    return jaxmbd.jit(residuals), jacobian


def block_result(result: FitResult, params: ParameterSet, z: np.ndarray) -> FitResult:
    """The part of `result` that belongs to `params` (its z, values and errors)."""
    keep = lambda d: {n: d[n] for n in params.names}
    index = [result.names.index(n) for n in params.names]
    return dataclasses.replace(result, names=params.names, units=params.units, initial=keep(result.initial), values=keep(result.values),
                               stderr=keep(result.stderr), z=z, correlation=np.asarray(result.correlation)[np.ix_(index, index)])  # fmt: skip


def evaluate(swing_fit: knee_swing_models.MultiSwingFit, foot: Any, train: Stride, heldout: Stride) -> tuple[dict, dict[str, Any]]:
    """Curves and report figures of the fitted swing model and foot on both strides: the swing
    problem's figures (with `train_knee_rmse_deg`, `heldout_knee_rmse_deg`) and the contact
    problem's as `<train|heldout>_grf_vertical_r`, `_grf_vertical_rms_pct_bw`, `_grf_ap_r`,
    `_grf_ap_rms_pct_bw` and `_cop_rms_m`."""
    knee_report, knee_curves = knee_swing_models.main_figures(swing_fit, heldout.swing)
    levelled = foot_contact.level(heldout.stance, train.stance, foot)
    grf_curves, grf = foot_contact.evaluate(foot, train.stance, levelled)
    report: dict[str, Any] = {"train_knee_rmse_deg": knee_report["train_rmse_deg"], "heldout_knee_rmse_deg": knee_report["heldout_rmse_deg"]}
    for tag in ("train", "heldout"):
        g = grf[tag]
        report.update({f"{tag}_grf_vertical_r": g["vertical"]["r"], f"{tag}_grf_vertical_rms_pct_bw": g["vertical"]["rms_bw_pct"],
                       f"{tag}_grf_ap_r": g["ap"]["r"], f"{tag}_grf_ap_rms_pct_bw": g["ap"]["rms_bw_pct"], f"{tag}_cop_rms_m": g["cop_rms_m"]})  # fmt: skip
    report["swing"] = knee_report
    return {"knee": knee_curves, "grf": grf_curves, "stances": {"train": train.stance, "heldout": levelled}}, report


def description(fit: JointFit) -> dict[str, Any]:
    """The report's account of the fit: `model_class`, `signals`, `weights` and `coupling` (text)."""
    swing = fit.swing.model_class
    names = [c.name for c in foot_contact.contacts(fit.foot)]
    first = foot_contact.contacts(fit.foot)[0]
    return {
        "model_class": f"swing: {swing.name} ({swing.describe()}), thigh motion prescribed; stance: {len(names)} contact spheres "
        f"({', '.join(names)}) on the measured foot motion, {first.law} normal force, {foot_contact.friction_text(first)}",
        "signals": "targets: measured knee flexion (rad) of the training stride's swing and the vertical and anterior-posterior "
        "ground reaction (N) of its stance; inputs: the measured hip centre, thigh and ankle angles in swing and the measured foot "
        "pose and velocity in stance (belt frame)",
        "weights": weights("those of the swing and contact problems, unweighted"),
        "coupling": "none: with the foot's motion prescribed in stance, no parameter enters both signals, so the Jacobian is block "
        "diagonal and the fit equals the swing and contact fits made apart",
    }


def weights(priors: str) -> dict[str, str]:
    """The report's `weights` of the knee and GRF rows, what the `priors` are, and how the
    standard errors treat the two signals (text)."""
    return {"knee_rows": f"{KNEE_WEIGHT:g} per deg of knee error at each sample",
            "grf_rows": f"{GRF_WEIGHT:g} per body weight of force error / sqrt(samples), vertical and AP", "priors": priors,
            "standard_errors": "the knee rows, the vertical GRF rows and the AP GRF rows (the priors with the knee rows and "
            "the vertical rows of their problems) have their own residual variances, so the standard errors do not depend "
            "on these weights"}  # fmt: skip


def plot_joint(fit: JointFit, path: str | os.PathLike[str]) -> None:
    """Measured against fitted knee flexion (swing) and vertical and AP ground reaction (stance)
    on the training and held-out strides (PNG, written atomically)."""
    from jaxmbd.files import figure, save_figure

    fig, axes = figure((11, 8), 3, 2)
    for col, tag in enumerate(("train", "heldout")):
        name = "training" if tag == "train" else "held-out"
        k = fit.curves["knee"][tag]
        ax = axes[0][col]
        ax.plot(k["elapsed_s"], np.rad2deg(k["measured"]), "k.", label="measured")
        ax.plot(k["elapsed_s"], np.rad2deg(k["fitted"]), "C0-", label="fitted")
        ax.plot(k["elapsed_s"], np.rad2deg(k["pendulum"]), "C3--", label="unfitted pendulum")
        ax.set_title(f"{name} swing: knee RMSE {fit.report[f'{tag}_knee_rmse_deg']:.2f} deg", fontsize=9)
        ax.set_xlabel("time from toe-off (s)")
        ax.set_ylabel("knee flexion (deg)")
        stance, g = fit.curves["stances"][tag], fit.curves["grf"][tag]
        for row, key, label in ((1, "fy", "vertical"), (2, "fx", "AP")):
            ax = axes[row][col]
            ax.plot(stance.time, getattr(stance, key), "k-", label="measured")
            ax.plot(stance.time, g[key], "C0--", label=fit.curves.get("predictor", "contact model"))
            r, rms = (fit.report[f"{tag}_grf_{'vertical' if key == 'fy' else 'ap'}_{m}"] for m in ("r", "rms_pct_bw"))
            ax.set_title(f"{name} stance: {label} GRF, r {r:.3f}, RMS {rms:.1f} % BW", fontsize=9)
            ax.set_ylabel("N")
        axes[2][col].set_xlabel("time (s)")
    axes[0][1].legend(fontsize=8)
    axes[1][1].legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
