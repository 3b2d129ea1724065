"""Measured swing phases for the swing-knee problem: the thigh's motion, the ankle angle and the
knee angle between toe-off and heel strike, with the segment geometry, from the Cleveland State
trial (marker lines) or an OpenSim inverse-kinematics file and its model.

Frames: each segment's frame has its origin at the proximal joint (hip, knee, ankle); for the CSU
trial its x axis is the marker line (RGTRO-RLEK, RLEK-RLM, RHEE-RMT5), for OpenSim it is the
model's planar body frame (`jaxmbd.biomech.legs`: any OpenSim gait model, legs found by topology).
In both, knee flexion = phi_thigh - phi_shank and the ankle angle is phi_foot - phi_shank (rad), so
the engine sees one convention. Swings are found from the ground reaction where there is one,
else from the foot kinematics.
"""

import dataclasses
import math
import os
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from jaxmbd.biomech import SagittalModel, csu_leg, whole_body
from jaxmbd.datasets import GaitEvents, PlanarGaitTrial, gait_events, lowpass, read_coordinates, read_osim, read_storage
from jaxmbd.biomech.gait7 import Segment
from jaxmbd.biomech.legs import Leg

# Spline knots reach this far beyond the swing (s), so that the drivers are smooth at its ends.
MARGIN = 0.05

#: The embedded CSU trial's right swings (toe-off, heel strike) s, from the 20 N force threshold.
CSU_SWINGS = ((7.986, 8.404), (9.173, 9.592))


@dataclasses.dataclass(frozen=True)
class Swing:
    """One measured swing.

    - `time` (n,) s: the samples from toe-off to heel strike (trial time); `knee` (n,) rad
      measured flexion there; `knee_rate0` rad/s at toe-off (filtered derivative).
    - `knots` (m,) s *from toe-off* over the swing plus `MARGIN`, and the driver samples there:
      `hip` (m, 2) m (hip centre), `thigh_angle` (m,) rad (thigh frame), `ankle` (m,) rad
      (phi_foot - phi_shank). Simulations run from t = 0 at toe-off, so that swings of the same
      length share one compiled program.
    - `thigh`, `shank`, `foot`: `Segment`s (mass kg, izz kg m^2, com and distal point m in the
      segment frame from its proximal joint); the foot's `distal` is the toe.
    - `label`: where it came from.
    """

    time: np.ndarray
    knee: np.ndarray
    knee_rate0: float
    knots: np.ndarray
    hip: np.ndarray
    thigh_angle: np.ndarray
    ankle: np.ndarray
    thigh: Segment
    shank: Segment
    foot: Segment
    label: str

    @property
    def duration(self) -> float:
        return float(self.time[-1] - self.time[0])

    @property
    def elapsed(self) -> np.ndarray:
        """(n,) s from toe-off."""
        return self.time - self.time[0]


def _window(time, start, stop, label):
    inside = np.nonzero((time >= start - 1e-9) & (time <= stop + 1e-9))[0]
    around = np.nonzero((time >= start - MARGIN - 1e-9) & (time <= stop + MARGIN + 1e-9))[0]
    if inside.size < 5:
        raise ValueError(f"{label}: the swing {start}-{stop} s has {inside.size} samples (trial {time[0]}-{time[-1]} s)")
    if around[0] > inside[0] - 2 or around[-1] < inside[-1] + 2:
        raise ValueError(f"{label}: the swing {start}-{stop} s is too close to the ends of the trial ({time[0]}-{time[-1]} s)")
    return inside, around


def csu_swings(
    trial: PlanarGaitTrial | str | os.PathLike[str] | None = None, windows: Sequence[tuple[float, float]] | None = CSU_SWINGS, *, mass: float = csu_leg.MASS, cutoff: float = 6.0
) -> list["Swing"]:
    """`Swing`s of a CSU trial (default the embedded one) between (toe-off, heel strike) times
    (None: the first two of `csu_swing_windows`), markers filtered as `csu_leg.leg_kinematics`
    at `cutoff` Hz, Winter's segment fractions of `mass` kg (csu_leg.WINTER) on the mean marker
    distances."""
    trial = csu_leg.load_trial(trial) if trial is None or isinstance(trial, (str, os.PathLike)) else trial
    if windows is None:
        found = csu_swing_windows(trial)
        if len(found) < 2:
            raise ValueError(f"{trial.source}: {len(found)} complete swing(s) found from the force plate; a fit needs two")
        windows = found[:2]
    kin = csu_leg.leg_kinematics(trial, cutoff)
    time = kin.time
    seg = {}
    for name in ("thigh", "shank"):
        fm, fc, fr = csu_leg.WINTER[name]
        length = kin.length[name]
        seg[name] = Segment(fm * mass, fm * mass * (fr * length) ** 2, (fc * length, 0.0), (length, 0.0))
    fm, fc, fr = csu_leg.WINTER["foot"]
    lf = kin.length["foot"]
    ankle_in_foot = kin.ankle_in_foot  # malleolus from the heel marker, foot frame
    seg["foot"] = Segment(fm * mass, fm * mass * (fr * lf) ** 2, tuple(np.array([fc * lf, 0.0]) - ankle_in_foot), tuple(np.array([lf, 0.0]) - ankle_in_foot))
    knee = kin.angle["thigh"] - kin.angle["shank"]
    knee_rate = kin.rate["thigh"] - kin.rate["shank"]
    ankle = kin.angle["foot"] - kin.angle["shank"]
    out = []
    for start, stop in windows:
        label = f"{trial.source} swing {start:.3f}-{stop:.3f} s"
        inside, around = _window(time, start, stop, label)
        out.append(
            Swing(time[inside], knee[inside], float(knee_rate[inside[0]]), time[around] - time[inside[0]], kin.marker("RGTRO")[around],
                  kin.angle["thigh"][around], ankle[around], seg["thigh"], seg["shank"], seg["foot"], label)
        )  # fmt: skip
    return out


def swings_from_force(time: npt.ArrayLike, vertical_force: npt.ArrayLike, threshold: float = 20.0) -> list[tuple[float, float]]:
    """(toe-off, heel strike) s of every swing in a vertical ground reaction of one foot (N):
    contact where it exceeds `threshold` N (`jaxmbd.datasets.gait_events`)."""
    return swings_of(gait_events(np.asarray(time, float), np.asarray(vertical_force, float), threshold))


def swings_from_kinematics(time: npt.ArrayLike, heel_x: np.ndarray, toe_x: np.ndarray, pelvis_x: np.ndarray) -> list[tuple[float, float]]:
    """(toe-off, heel strike) s from foot kinematics alone (`jaxmbd.biomech.whole_body.zeni_events`,
    Zeni et al. 2008)."""
    return swings_of(whole_body.zeni_events(time, heel_x, toe_x, pelvis_x))


def swings_of(events: GaitEvents) -> list[tuple[float, float]]:
    """(toe-off, heel strike) s: each toe-off of `events` with the next heel strike."""
    out = []
    for toe_off in events.toe_offs:
        later = events.heel_strikes[events.heel_strikes > toe_off]
        if later.size:
            out.append((float(toe_off), float(later[0])))
    return out


def usable(windows: Sequence[tuple[float, float]], time: npt.ArrayLike) -> list[tuple[float, float]]:
    """The swings that `_window` accepts: enough samples, `MARGIN` to spare at both ends."""
    out = []
    for start, stop in windows:
        try:
            _window(time, start, stop, "")
        except ValueError:
            continue
        out.append((start, stop))
    return out


@dataclasses.dataclass(frozen=True)
class OpenSimTrial:
    """An OpenSim trial prepared for swing fits: its `SagittalModel`, the side's `Leg`, the
    coordinate samples (`time` (n,) s, `values` (n, ncoord) filtered, SI) and the leg's motion."""

    sagittal: SagittalModel
    leg: Leg
    time: np.ndarray
    motion: dict
    source: str
    mass_scale: float
    warnings: tuple[str, ...] = ()


def opensim_trial(
    ik_path: str | os.PathLike[str], osim_path: str | os.PathLike[str], side: str = "l", *, cutoff: float = 6.0, in_degrees: bool | None = None, mass: float | None = None
) -> "OpenSimTrial":
    """Read an OpenSim IK (or states) file for any OpenSim gait model (2.x, 3.x, 4.x XML): the
    model's coordinates with the one angle-unit rule (`jaxmbd.datasets.read_coordinates`),
    low-pass filtered at `cutoff` Hz, and the side's leg (`jaxmbd.biomech.legs`). `mass` kg
    scales the model's segment masses and inertias to that body mass."""
    from jaxmbd.biomech.checks import check_segments
    from jaxmbd.biomech.legs import leg_motion, legs
    from jaxmbd.biomech.sagittal import SagittalModel

    osim = read_osim(osim_path)
    sag = SagittalModel(osim)
    notes = tuple(check_segments(sag))
    found = legs(sag)
    if side not in found:
        raise ValueError(f"{osim_path}: the model has no {'right' if side == 'r' else 'left'} leg (it has {sorted(found)})")
    coords = read_coordinates(read_storage(ik_path), osim, in_degrees=in_degrees)
    time = coords.time
    rate = 1.0 / float(np.mean(np.diff(time)))
    values = lowpass(coords.values, rate, cutoff) if cutoff and cutoff > 0 else coords.values
    scale = 1.0 if mass is None or osim.total_mass <= 0 else float(mass) / osim.total_mass
    return OpenSimTrial(sag, found[side], time, leg_motion(sag, found[side], values), os.fspath(ik_path), scale, notes)


def opensim_swing_windows(trial: OpenSimTrial, grf_path: str | os.PathLike[str] | None = None) -> tuple[list[tuple[float, float]], str]:
    """The usable swings of a trial and how they were found: from the vertical ground reaction
    of the force group nearest the leg's foot (`grf_path`), else from the foot kinematics."""
    if grf_path is not None:
        from jaxmbd.biomech.external_loads import STANCE_FORCE
        from jaxmbd.datasets import read_grf

        grf = read_grf(grf_path)
        t = np.asarray(grf.time)
        heel = np.column_stack([np.interp(t, trial.time, trial.motion["heel"][:, k]) for k in range(2)])
        best, force = np.inf, None
        for g in grf.groups.values():
            stance = np.asarray(g.force)[:, 1] > STANCE_FORCE
            if stance.any():
                distance = float(np.mean(np.abs(np.asarray(g.point)[stance, 0] - heel[stance, 0])))
                if distance < best:
                    best, force = distance, np.asarray(g.force)[:, 1]
        if force is not None:
            return usable(swings_from_force(t, force), trial.time), f"vertical ground reaction above {STANCE_FORCE:g} N ({grf_path})"
    m = trial.motion
    found = swings_from_kinematics(trial.time, m["heel"][:, 0], m["toe"][:, 0], m["pelvis"][:, 0])
    return usable(found, trial.time), "foot kinematics (heel and toe farthest ahead of and behind the pelvis)"


def opensim_swings(trial: OpenSimTrial, windows: Sequence[tuple[float, float]]) -> list[Swing]:
    """`Swing`s of an `OpenSimTrial` between (toe-off, heel strike) times; segments from the
    model's leg (`Leg`), knee flexion = phi_thigh - phi_shank whatever the model's sign."""
    m, leg, scale = trial.motion, trial.leg, trial.mass_scale
    time = trial.time
    seg = {name: dataclasses.replace(getattr(leg, name), mass=getattr(leg, name).mass * scale, izz=getattr(leg, name).izz * scale)
           for name in ("thigh", "shank", "foot")}  # fmt: skip
    knee_rate = np.gradient(m["knee"], time)
    out = []
    for start, stop in windows:
        label = f"{trial.source} {leg.side} swing {start:.3f}-{stop:.3f} s"
        inside, around = _window(time, start, stop, label)
        out.append(
            Swing(time[inside], m["knee"][inside], float(knee_rate[inside[0]]), time[around] - time[inside[0]], m["hip"][around],
                  m["thigh_angle"][around], m["ankle"][around], seg["thigh"], seg["shank"], seg["foot"], label)
        )  # fmt: skip
    return out


def csu_swing_windows(trial: PlanarGaitTrial) -> list[tuple[float, float]]:
    """The usable swings of a CSU trial from its force plate (vertical force above 20 N)."""
    return usable(swings_from_force(trial.time, trial.force[:, 1]), trial.time)


def replay(source: Swing, target: Swing) -> np.ndarray:
    """The knee curve of `source` time-normalised onto `target`'s samples (n_target,) rad: the
    baseline a fitted model has to beat."""
    u_source = (source.time - source.time[0]) / source.duration
    u_target = (target.time - target.time[0]) / target.duration
    return np.interp(u_target, u_source, source.knee)


#: An unfitted pendulum that misses the measured swing by more than this (deg RMS), or a swing
#: whose knee flexion spans less or more than `KNEE_SPAN_DEG`, says the data or the model is off.
IMPLAUSIBLE_PENDULUM_DEG = 30.0
KNEE_SPAN_DEG = (15.0, 150.0)


def plausibility(swings: Sequence["Swing"], pendulum_rmse_deg: float) -> list[str]:
    """Warnings for swings no human knee makes, or an unfitted baseline far off the data."""
    notes = []
    for s in swings:
        span = float(np.rad2deg(np.ptp(s.knee)))
        if not KNEE_SPAN_DEG[0] <= span <= KNEE_SPAN_DEG[1]:
            notes.append(f"{s.label}: the knee flexes through {span:.1f} deg, outside {KNEE_SPAN_DEG[0]:g}-{KNEE_SPAN_DEG[1]:g} deg of "
                         "a swing: check the angle unit, the side and the swing times")  # fmt: skip
    if pendulum_rmse_deg > IMPLAUSIBLE_PENDULUM_DEG:
        notes.append(f"the unfitted pendulum misses the held-out swing by {pendulum_rmse_deg:.1f} deg RMS (more than "
                     f"{IMPLAUSIBLE_PENDULUM_DEG:g}): the segments or the measured angles are likely wrong")  # fmt: skip
    return notes


def rms_deg(error_rad: npt.ArrayLike) -> float:
    return float(np.rad2deg(math.sqrt(float(np.mean(np.square(error_rad))))))
