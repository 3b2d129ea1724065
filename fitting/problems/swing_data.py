"""Measured swing phases for the swing-knee problem: the thigh's motion, the ankle angle and the
knee angle between toe-off and heel strike, with the segment geometry, from the Cleveland State
trial (marker lines) or an OpenSim inverse-kinematics file and its model.

Frames: each segment's frame has its origin at the proximal joint (hip, knee, ankle); for the CSU
trial its x axis is the marker line (RGTRO-RLEK, RLEK-RLM, RHEE-RMT5), for OpenSim it is the
model's segment frame. In both, knee flexion = phi_thigh - phi_shank and the ankle angle is
phi_foot - phi_shank (rad), so the engine sees one convention.
"""

import dataclasses
import math

import numpy as np

from jaxmbd import gait_csu
from jaxmbd.datasets import lowpass, opensim_coordinates_to_engine, read_storage
from jaxmbd.datasets import read_osim
from jaxmbd.models.gait7 import Segment, segments_from_osim

# Spline knots reach this far beyond the swing (s), so that the drivers are smooth at its ends.
MARGIN = 0.05

#: The embedded CSU trial's right swings (toe-off, heel strike) s, from the 20 N force threshold.
CSU_SWINGS = ((7.986, 8.404), (9.173, 9.592))
#: subject01_walk swings (toe-off, heel strike) s, per side.
SUBJECT01_SWINGS = {"l": ((0.788, 1.245), (2.017, 2.459)), "r": ((0.165, 0.618), (1.409, 1.852))}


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


def csu_swings(trial=None, windows=CSU_SWINGS, *, mass=67.2, cutoff=6.0):
    """`Swing`s of a CSU trial (default the embedded one) between (toe-off, heel strike) times,
    markers filtered as `gait_csu.leg_kinematics` at `cutoff` Hz, Winter's segment fractions of
    `mass` kg (gait_csu.WINTER) on the mean marker distances."""
    trial = gait_csu.load_trial(trial) if trial is None or isinstance(trial, str) else trial
    kin = gait_csu.leg_kinematics(trial, cutoff)
    time = kin.time
    seg = {}
    for name in ("thigh", "shank"):
        fm, fc, fr = gait_csu.WINTER[name]
        length = kin.length[name]
        seg[name] = Segment(fm * mass, fm * mass * (fr * length) ** 2, (fc * length, 0.0), (length, 0.0))
    fm, fc, fr = gait_csu.WINTER["foot"]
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


def opensim_swings(ik_path, osim_path, side="l", windows=None, *, cutoff=6.0, model="gait10dof18musc"):
    """`Swing`s of an OpenSim walk: coordinates from the IK file (`ik_path`, degrees, converted
    to the engine's convention for `model`) low-pass filtered at `cutoff` Hz (OpenSim's
    coordinate filter), segments from the .osim bodies (`segments_from_osim`, knee centre at
    full extension); hip centre = pelvis origin + R(pelvis_tilt) hip location in the pelvis."""
    windows = SUBJECT01_SWINGS[side] if windows is None else windows
    st = opensim_coordinates_to_engine(read_storage(ik_path), model)
    time = np.asarray(st.time, float)
    rate = 1.0 / float(np.mean(np.diff(time)))
    col = lambda name: lowpass(np.asarray(st.column(name), float), rate, cutoff)
    tilt, tx, ty = col("pelvis_tilt"), col("pelvis_tx"), col("pelvis_ty")
    hip_flexion, knee, ankle = col(f"hip_flexion_{side}"), col(f"knee_angle_{side}"), col(f"ankle_angle_{side}")
    osim = read_osim(osim_path)
    segments = segments_from_osim(osim, side)
    hip_in_pelvis = np.asarray(osim.joints[f"hip_{side}"].parent.translation, float)[:2]
    c, s = np.cos(tilt), np.sin(tilt)
    hip = np.column_stack([tx + c * hip_in_pelvis[0] - s * hip_in_pelvis[1], ty + s * hip_in_pelvis[0] + c * hip_in_pelvis[1]])
    thigh_angle = tilt + hip_flexion
    knee_rate = np.gradient(knee, time)
    # engine convention: knee flexion positive = phi_thigh - phi_shank; ankle = phi_foot - phi_shank
    out = []
    for start, stop in windows:
        label = f"{ik_path} {side} swing {start:.3f}-{stop:.3f} s"
        inside, around = _window(time, start, stop, label)
        out.append(
            Swing(time[inside], knee[inside], float(knee_rate[inside[0]]), time[around] - time[inside[0]], hip[around], thigh_angle[around],
                  ankle[around], segments.thigh, segments.shank, segments.foot, label)
        )  # fmt: skip
    return out


def replay(source: Swing, target: Swing) -> np.ndarray:
    """The knee curve of `source` time-normalised onto `target`'s samples (n_target,) rad: the
    baseline a fitted model has to beat."""
    u_source = (source.time - source.time[0]) / source.duration
    u_target = (target.time - target.time[0]) / target.duration
    return np.interp(u_target, u_source, source.knee)


def rms_deg(error_rad) -> float:
    return float(np.rad2deg(math.sqrt(float(np.mean(np.square(error_rad))))))
