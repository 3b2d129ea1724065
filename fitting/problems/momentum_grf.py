"""Each foot's ground reaction predicted from the whole-body kinematics of an OpenSim trial
(`jaxmbd.biomech.whole_body`: the momentum balance of all bodies, split between the feet by
kinematic gait events), with one parameter fitted on the training stance: the delay (s) from
the heel's furthest forward position to the foot's landing. The delay is the grid point of
`DELAYS` with the lowest training error (vertical and AP force squared, the contact fit's
weighting); the held-out stance plays no part. Reported with the contact fit's figures
(`foot_contact.metrics`, and the centre-of-pressure RMS over the samples with measured
fy > 20 % BW) on the same stances.
"""

import dataclasses
import math
import os
from typing import Any

import numpy as np

from jaxmbd.biomech import whole_body
from jaxmbd.biomech.legs import legs
from jaxmbd.biomech.sagittal import SagittalModel
from jaxmbd.datasets import read_osim

from .foot_contact import Stance, metrics, without_cop
from .foot_contact_data import coordinate_splines

#: Heel-strike delays (s) searched on the training stance.
DELAYS = np.round(np.arange(0.0, 0.0605, 0.001), 6)


@dataclasses.dataclass(frozen=True)
class MomentumFit:
    """`strike_delay` s (fitted), `cutoff` Hz, predicted `curves` {train|heldout: {"fy", "fx"}
    (n,) N, "cop" (n,) m lab x}, `report` {train|heldout: {vertical|ap: metrics, cop_rms_m}}, and
    the kinematic `events`."""

    strike_delay: float
    cutoff: float
    curves: dict[str, dict[str, np.ndarray]]
    report: dict[str, dict[str, Any]]
    events: dict[str, Any]


@dataclasses.dataclass(frozen=True)
class MomentumTrial:
    """An OpenSim trial read for the momentum balance: the `model` (`OsimModel`), its
    `sagittal` model and `legs`, and the IK coordinate `spline` filtered at `cutoff` Hz."""

    model: Any
    sagittal: SagittalModel
    legs: dict
    spline: Any
    cutoff: float

    @classmethod
    def load(cls, ik: str | os.PathLike[str], osim: str | os.PathLike[str], *, in_degrees: bool | None = None,
             cutoff: float = whole_body.CUTOFF) -> "MomentumTrial":  # fmt: skip
        """The trial `ik` of model `osim` (`in_degrees` overrides the file's angle unit)."""
        model = read_osim(osim)
        sag = SagittalModel(model)
        return cls(model, sag, legs(sag), coordinate_splines(sag, ik, in_degrees=in_degrees, cutoff=cutoff), cutoff)

    def scale(self, stance: Stance) -> float:
        """The factor from the model's masses to `stance`'s body weight (a --mass other than the model's)."""
        return stance.body_weight / (self.model.total_mass * float(np.linalg.norm(self.model.gravity)))

    def total(self, t: np.ndarray) -> np.ndarray:
        """`whole_body.momentum_ground_reaction` (n, 3) N at times t (n,) s, each distinct time evaluated once."""
        unique, index = np.unique(t, return_inverse=True)
        return whole_body.momentum_ground_reaction(self.sagittal.kinematics, self.spline, unique)[index]


def fit_momentum(trial: MomentumTrial, train: Stance, heldout: Stance) -> MomentumFit:
    """The momentum prediction of `train` and `heldout` (stances of `trial`) with the heel-strike
    delay fitted on `train` (see the module docstring); the model's masses scaled to each
    stance's body weight."""
    kin, spline = trial.sagittal.kinematics, trial.spline
    events = whole_body.kinematic_events(kin, trial.legs, spline, float(spline.x[0]), float(spline.x[-1]))
    stances = {"train": train, "heldout": heldout}
    totals = {tag: trial.total(s.time) for tag, s in stances.items()}
    delayed = lambda delay: {k: dataclasses.replace(e, heel_strikes=e.heel_strikes + delay) for k, e in events.items()}

    def predicted(tag, delay):
        """((n, 3) N, {side: Split}) of stance `tag` with heel strikes delayed by `delay` s."""
        split = whole_body.support_split(stances[tag].time, delayed(delay))
        mine = split[stances[tag].side]
        return trial.scale(stances[tag]) * mine.apply(totals[tag], trial.total(mine.strike)), split

    def cost(delay):
        f, _ = predicted("train", delay)
        return float(np.sum((f[:, 1] - train.fy) ** 2 + (f[:, 0] - train.fx) ** 2))

    delay = float(DELAYS[int(np.argmin([cost(d) for d in DELAYS]))])
    curves, report = {}, {}
    for tag, s in stances.items():
        f, split = predicted(tag, delay)
        cop = whole_body.centres_of_pressure(kin, trial.legs, spline, s.time, split)[s.side]
        curves[tag] = {"fy": f[:, 1], "fx": f[:, 0], "cop": cop}
        loaded = s.fy > 0.2 * s.body_weight
        cop_rms = math.nan if without_cop(s) else float(np.sqrt(np.mean((cop - s.cop)[loaded] ** 2)))
        report[tag] = {"vertical": metrics(f[:, 1], s.fy, s.body_weight), "ap": metrics(f[:, 0], s.fx, s.body_weight), "cop_rms_m": cop_rms}
    return MomentumFit(delay, trial.cutoff, curves, report, delayed(delay))


def report_entry(fit: MomentumFit) -> dict[str, Any]:
    """The fit as a report section: method, `strike_delay_s`, `cutoff_hz`, the kinematic events,
    `<train|heldout>_grf_<vertical|ap>_<r|rms_pct_bw>` and `<train|heldout>_cop_rms_m`."""
    out: dict[str, Any] = {
        "method": "each foot's part of the whole-body momentum balance M (a_com - g) of all the model's bodies, split by kinematic "
        "gait events (heel strike: heel furthest in front of the pelvis plus the fitted delay; toe-off: toe furthest behind it): "
        "over double support the trailing foot carries the total at the leading heel strike falling linearly to 0 at its toe-off, "
        "the leading foot the rest; no force data but the training stance's, for the delay",
        "strike_delay_s": fit.strike_delay,
        "cutoff_hz": fit.cutoff,
        "events": {side: {"heel_strikes_s": e.heel_strikes.tolist(), "toe_offs_s": e.toe_offs.tolist()} for side, e in fit.events.items()},
    }
    for tag, r in fit.report.items():
        out |= {f"{tag}_grf_vertical_r": r["vertical"]["r"], f"{tag}_grf_vertical_rms_pct_bw": r["vertical"]["rms_bw_pct"],
                f"{tag}_grf_ap_r": r["ap"]["r"], f"{tag}_grf_ap_rms_pct_bw": r["ap"]["rms_bw_pct"], f"{tag}_cop_rms_m": r["cop_rms_m"]}  # fmt: skip
    return out
