"""The joint fit with the stance from whole-body momentum: knee angles in swing and the stance
foot's ground reaction from one parameter vector, coupled through the shank and foot masses.

The swing block is `joint_gait`'s (the swing model class on the stride's swing, output error in
deg). The stance foot's ground reaction is its part of the whole-body momentum balance, sum
over the OpenSim bodies of m (a - g) (`jaxmbd.biomech.whole_body`, IK at 6 Hz), split between the
feet by kinematic gait events with the heel-strike delay fitted on the training stance alone
(`momentum_grf.fit_momentum`). The masses are the model's, scaled to the body weight, except
that every shank and foot body of both legs takes the fitted shank and foot mass over their
priors (the swing model stands for both legs, as when it predicts the other leg's swing), and
the mass they gain or lose is taken from the root body (the pelvis), so that the total stays the
weighed one. The shank and foot masses therefore enter both the swing dynamics and the momentum
balance (through the difference of their accelerations from the pelvis's): the Jacobian is not
block diagonal and the fit is one Levenberg-Marquardt problem. The residuals are [knee rows *
`KNEE_WEIGHT`, GRF rows * `GRF_WEIGHT`, swing priors], as in `joint_gait`; the standard errors
take the knee rows (with the priors) and the GRF rows as two signals, each with its own residual
variance (`least_squares(groups=...)`), so that they are those of this estimate whatever units
the two signals are weighted in.

Needs an OpenSim trial (every body's motion). The centres of pressure are `momentum_grf`'s
(the angular momentum balance with the model's masses, not the fitted shank and foot masses).
"""

import dataclasses
import math
import os
from typing import Any

import jax.numpy as jnp
import numpy as np

import jaxmbd
from jaxmbd.biomech import whole_body

from ..optimize import least_squares, resumable
from . import foot_contact, knee_swing, knee_swing_models, momentum_grf
from .joint_gait import GRF_WEIGHT, KNEE_WEIGHT, JointFit, Stride, block_result, swing_block, weights
from .foot_contact import Stance


@dataclasses.dataclass(frozen=True)
class MomentumStance:
    """The terms of one stance's predicted reaction at its n samples and then at the n
    heel-strike times of its split (2n rows, [x, y] N): `base` sum of m (a - g) with the model's
    masses, `shank` and `foot` the same over the shank and foot bodies of both legs, `root` a - g
    of the root body (m/s^2); `own`, `carried` (n,) the stance foot's `whole_body.Split`
    weights; `shank_mass`, `foot_mass` (kg) one leg's segment masses that `forces` scales from,
    and `shank_total`, `foot_total` (kg) both legs' masses of those bodies."""

    own: np.ndarray
    carried: np.ndarray
    base: np.ndarray
    shank: np.ndarray
    foot: np.ndarray
    root: np.ndarray
    shank_mass: float
    foot_mass: float
    shank_total: float
    foot_total: float

    def forces(self, shank_mass, foot_mass):
        """(n, 2) [AP, vertical] N of the stance foot with these shank and foot masses (kg, traceable)."""
        ds, df = shank_mass / self.shank_mass - 1.0, foot_mass / self.foot_mass - 1.0
        moved = ds * self.shank_total + df * self.foot_total
        total = self.base + ds * self.shank + df * self.foot - moved * self.root
        n = self.own.shape[0]
        return jnp.asarray(self.own)[:, None] * total[:n] + jnp.asarray(self.carried)[:, None] * total[n:]


def momentum_stances(trial: momentum_grf.MomentumTrial, stances: dict[str, Stance], events: dict, shank_mass: float,
                     foot_mass: float) -> dict[str, MomentumStance]:  # fmt: skip
    """{tag: `MomentumStance`} of the `stances` {tag: Stance} of `trial`, split by the kinematic
    `events` ({side: GaitEvents}, with their delay); `shank_mass`, `foot_mass` (kg) the swing
    model's priors of one leg."""
    model, sag = trial.model, trial.sagittal
    members = lambda planar: sag.bodies[sag.names.index(planar)].members
    shank = [b for leg in trial.legs.values() for b in members(leg.chain[1])]
    foot = [b for leg in trial.legs.values() for planar in leg.chain[2:] for b in members(planar)]
    root = sag.kinematics.bodies[0]
    out = {}
    for tag, s in stances.items():
        scale = trial.scale(s)
        split = whole_body.support_split(s.time, events)[s.side]
        a = whole_body.body_accelerations(sag.kinematics, trial.spline, np.concatenate([s.time, split.strike]))
        term = lambda names: scale * np.sum([model.bodies[b].mass * a[b][:, :2] for b in names], axis=0)
        out[tag] = MomentumStance(split.own, split.carried, term(sag.kinematics.bodies), term(shank), term(foot), a[root][:, :2], shank_mass,
                                  foot_mass, scale * sum(model.bodies[b].mass for b in shank), scale * sum(model.bodies[b].mass for b in foot))  # fmt: skip
    return out


def _grf_rows(stance_terms: MomentumStance, stance: Stance, shank_mass, foot_mass):
    f = stance_terms.forces(shank_mass, foot_mass)
    scale = stance.body_weight * math.sqrt(stance.time.shape[0])
    return jnp.concatenate([(f[:, 1] - stance.fy) / scale, (f[:, 0] - stance.fx) / scale])


def fit_joint_momentum(
    train: Stride, heldout: Stride, ik: str | os.PathLike[str], osim: str | os.PathLike[str], *,
    model_class: knee_swing_models.SwingModelClass = knee_swing_models.MODEL_CLASSES["passive"], in_degrees: bool | None = None,
    max_iter: int = 60, out: str | os.PathLike[str] | None = None, resume: bool = False, progress: bool = True,
) -> JointFit:  # fmt: skip
    """Fit the swing model class to `train`'s knee angles and, through the shank and foot
    masses, its stance's momentum-balance ground reaction (see the module docstring); evaluate
    both on `heldout`. The heel-strike delay is fitted first, on `train`'s stance alone. `out`
    gets the checkpoint in start-0/ (`resume` continues it). `JointFit.foot` is the
    `momentum_grf.MomentumFit` of the delay."""
    swings, refs, swing_params, prog, swing_args, knee_rows = swing_block(train.swing, heldout.swing, model_class, None)
    swing_residuals = lambda zs: prog.residuals(zs, *swing_args)
    trial = momentum_grf.MomentumTrial.load(ik, osim, in_degrees=in_degrees)
    delay = momentum_grf.fit_momentum(trial, train.stance, heldout.stance)
    stances = {"train": train.stance, "heldout": heldout.stance}
    terms = momentum_stances(trial, stances, delay.events, train.swing.shank.mass, train.swing.foot.mass)

    def masses(z):
        values = swing_params.values(z)
        return values["bodies.shank.mass"], values["bodies.foot.mass"]

    def residuals(z):
        knee = swing_residuals(z)
        grf = _grf_rows(terms["train"], train.stance, *masses(z))
        return jnp.concatenate([KNEE_WEIGHT * knee[:knee_rows], GRF_WEIGHT * grf, knee[knee_rows:]])

    folder = None if out is None else foot_contact.start_folder(out, 0)
    again = resumable(folder, resume)
    z0 = None if again else knee_swing.grid_start(swing_params, swing_residuals)
    grf_rows = 2 * train.stance.time.shape[0]
    knee_and_priors = np.r_[np.arange(knee_rows), knee_rows + grf_rows + np.arange(swing_params.nprior)]
    result = least_squares(jaxmbd.jit(residuals), swing_params, z0=z0, max_iter=max_iter, out=folder, resume=again, progress=progress,
                           data_rows=knee_rows + grf_rows, groups=[knee_and_priors, *foot_contact.grf_groups(grf_rows // 2, knee_rows)])  # fmt: skip
    z = np.asarray(result.z)
    swing_fit = knee_swing_models.MultiSwingFit(block_result(result, swing_params, z), swing_params, model_class, refs, tuple(swings[:1]), prog)
    knee_report, knee_curves = knee_swing_models.main_figures(swing_fit, swings[1])
    shank, foot = (float(v) for v in masses(jnp.asarray(z)))
    report: dict[str, Any] = {"train_knee_rmse_deg": knee_report["train_rmse_deg"], "heldout_knee_rmse_deg": knee_report["heldout_rmse_deg"]}
    grf_curves = {}
    for tag, s in stances.items():
        f = np.asarray(terms[tag].forces(shank, foot))
        grf_curves[tag] = {"fy": f[:, 1], "fx": f[:, 0]}
        v, ap = foot_contact.metrics(f[:, 1], s.fy, s.body_weight), foot_contact.metrics(f[:, 0], s.fx, s.body_weight)
        report |= {f"{tag}_grf_vertical_r": v["r"], f"{tag}_grf_vertical_rms_pct_bw": v["rms_bw_pct"], f"{tag}_grf_ap_r": ap["r"],
                   f"{tag}_grf_ap_rms_pct_bw": ap["rms_bw_pct"], f"{tag}_cop_rms_m": delay.report[tag]["cop_rms_m"]}  # fmt: skip
    report["strike_delay_s"] = delay.strike_delay
    report["swing"] = knee_report
    curves = {"knee": knee_curves, "grf": grf_curves, "stances": stances, "predictor": "momentum balance"}
    train_fit = dataclasses.replace(train, swing=swings[0])
    return JointFit(result, swing_params, swing_fit, delay, train_fit, dataclasses.replace(heldout, swing=swings[1]), curves, report)


def description(fit: JointFit) -> dict[str, Any]:
    """The report's account of the fit: `model_class`, `signals`, `weights`, `coupling` (text)."""
    swing = fit.swing.model_class
    return {
        "model_class": f"swing: {swing.name} ({swing.describe()}), thigh motion prescribed; stance: the stance foot's part of the "
        "whole-body momentum balance (all bodies of the OpenSim model, IK at 6 Hz), split by kinematic gait events with a heel-strike "
        f"delay of {1000 * fit.report['strike_delay_s']:.0f} ms fitted on the training stance",
        "signals": "targets: measured knee flexion (rad) of the training stride's swing and the vertical and anterior-posterior "
        "ground reaction (N) of its stance; inputs: the measured hip centre, thigh and ankle angles in swing and every body's "
        "motion (IK) in stance",
        "weights": weights("those of the swing problem, unweighted"),
        "centre_of_pressure": "from the whole-body angular momentum balance with the model's masses in single support, at the "
        "trailing foot's toe and the leading foot's heel over double support (momentum_grf)",
        "coupling": "the shank and foot masses enter both signals: the swing dynamics and the momentum balance (each shank and foot "
        "body of both legs scaled to them, the difference taken from the pelvis, the total mass held), so one Levenberg-Marquardt "
        "fit of the whole vector",
    }
