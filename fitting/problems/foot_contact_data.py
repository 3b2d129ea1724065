"""Measured stances for the foot-contact problem: each foot's prescribed motion and its measured
ground reaction between heel strike and toe-off, from the Cleveland State trial (markers and
force plate) or any OpenSim gait trial (IK coordinates, model, GRF file).

The trials are on treadmills, so each stance's foot state is taken in the frame of the belt (an
inertial frame moving at the belt velocity, the median ankle x velocity in stance, that
coincides with the lab at the stance's first sample), where the ground is still. Forces and the
centre of pressure stay in the lab frame.

* CSU: the foot is the marker segment of `jaxmbd.biomech.csu_leg` (origin at the ankle marker
  RLM, x along RHEE -> RMT5), Winter's foot (0.0145 of body mass, centre of mass half way along
  RHEE -> RMT5, radius of gyration 0.475 of that length), its pose and velocity from the
  filtered markers (`csu_leg.leg_kinematics`); fy = FP2.ForY, fx = FP2.ForX, centre of pressure
  x = MomZ / ForY (the plate's moment about the origin of a force on the surface y = 0). The
  start layout of the spheres comes from the markers: heel under RHEE, forefoot under RMT5, toe
  `TOE_AHEAD` in front of it.
* OpenSim: the legs and feet of the model by topology (`jaxmbd.biomech.legs`), the coordinates in
  SI by the project's one angle-unit rule (`jaxmbd.datasets.read_coordinates`), low-pass
  filtered and splined; the foot is everything below the shank, its frame the planar frame of
  the first foot body with the origin at the ankle. Each foot's GRF columns: the ExternalLoads
  mapping when one is given, else the side in the column names (``ground_force_r_vy``,
  ``r_ground_force_vy``), else the force group whose centre of pressure lies nearest the foot's
  bodies in stance (`jaxmbd.biomech.external_loads.loads_by_nearest_body`).
"""

import dataclasses
import os
from collections.abc import Mapping

import numpy as np
import numpy.typing as npt
from jaxtyping import Array, ArrayLike, Float
from scipy.interpolate import CubicSpline

from jaxmbd.biomech import csu_leg
from jaxmbd.biomech.gait7 import Segment
from jaxmbd.biomech.legs import Leg, legs
from jaxmbd.biomech.sagittal import SagittalModel
from jaxmbd.datasets import DataFormatError, PlanarGaitTrial, gait_events, lowpass, read_coordinates, read_grf, read_osim, read_storage
from jaxmbd.geometry import rotate

#: Sphere centres {name: (x, y) m} in the foot's segment frame.
Spheres = Mapping[str, tuple[float, float]]

G = 9.80665
# IK / marker low-pass cutoff (Hz) of the default fit (see foot_contact and docs/contact-fitting.md).
CUTOFF = 12.0
# Evaluation rate (Hz) of OpenSim stances: every third sample of 600 Hz force plates.
RATE = 200.0
# Time kept before heel strike and after toe-off (s), so that force predicted in swing costs.
MARGIN = 0.04
# Time step of the central differences of the (spline) foot positions (s).
FD_STEP = 1e-5
# Vertical force (N) above which a foot is in stance.
STANCE_FORCE = 20.0
# CSU start layout: the toe sphere this far (m) ahead of RMT5 along the foot axis, and every
# sphere's centre one radius (m) below its marker.
TOE_AHEAD = 0.06
RADIUS = 0.03
# Force-group keys of `read_grf` that name a foot (``ground_force_r_vy``, ``r_ground_force_vy``).
NAMED_SIDES = {"r": "r", "l": "l", "right": "r", "left": "l"}


@dataclasses.dataclass(frozen=True)
class Stance:
    """One foot's stance: `time` (n,) s; measured `fy`, `fx` (n,) N (vertical, AP) and `cop` (n,)
    m (lab frame); the foot's centre-of-mass state `q`, `qd` (n, 3) [x, y, phi] m, rad and m/s,
    rad/s in the belt frame, which moves at `belt_velocity` m/s and coincides with the lab at
    time[0]; `heel_strike`, `toe_off` s; `body_weight` N; `side` "r"/"l"; `foot` the foot's
    `Segment` (mass, inertia, centre of mass in its segment frame); `layout` the start sphere
    centres {name: (x, y) m, segment frame} the data suggest (None: `foot_contact.SPHERES`);
    `source` where it came from; `delay` s: the foot's motion at time t is the kinematics' at t +
    `delay` (a lag of the kinematics behind the force plate, fitted by `foot_contact.fit_grf_delays`)."""

    side: str
    time: np.ndarray
    fy: np.ndarray
    fx: np.ndarray
    cop: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    belt_velocity: float
    heel_strike: float
    toe_off: float
    body_weight: float
    foot: Segment
    layout: Spheres | None = None
    source: str = ""
    delay: float = 0.0

    @property
    def com(self) -> np.ndarray:
        """(2,) m: the foot's centre of mass in its segment frame."""
        return np.asarray(self.foot.com, float)

    @property
    def in_stance(self) -> np.ndarray:
        """(n,) bool: between heel strike and toe-off."""
        return (self.time >= self.heel_strike) & (self.time <= self.toe_off)

    def lab_x(self, x: Float[ArrayLike, " n"]) -> Float[Array, " n"] | np.ndarray:
        """Lab-frame x (n,) m of belt-frame x (n,) m."""
        return x + self.belt_velocity * (self.time - self.time[0])


def _in_belt_frame(t, q, qd, ankle_vx, stance):
    """q, qd (n, 3) moved into the frame of the belt, and the belt velocity (m/s): the median ankle
    x velocity (n,) over the samples `stance` (n,) bool."""
    belt = float(np.median(ankle_vx[stance]))
    q, qd = q.copy(), qd.copy()
    q[:, 0] -= belt * (t - t[0])
    qd[:, 0] -= belt
    return q, qd, belt


def complete_stances(time: npt.ArrayLike, fy: npt.ArrayLike, t0: float, t1: float, margin: float = MARGIN) -> list[tuple[float, float]]:
    """(heel strike, toe-off) s of every stance in the vertical force fy (n,) N at `time` (n,) s
    (above `STANCE_FORCE`) whose window +- `margin` lies inside t0-t1 s."""
    events = gait_events(np.asarray(time, float), np.asarray(fy, float), STANCE_FORCE)
    out = []
    for hs in events.heel_strikes:
        later = events.toe_offs[events.toe_offs > hs]
        if later.size and hs - margin >= t0 - 1e-9 and later[0] + margin <= t1 + 1e-9:
            out.append((float(hs), float(later[0])))
    return out


def _later(t: np.ndarray, x: np.ndarray, tk: np.ndarray, delay: float) -> np.ndarray:
    """Samples x (n, ...) at times t (n,) s read at tk + `delay` (m,) s: the rows themselves when
    `delay` is 0, else linear interpolation."""
    if delay == 0.0:
        return x[np.searchsorted(t, tk)]
    flat = x.reshape(len(t), -1)
    return np.column_stack([np.interp(tk + delay, t, c) for c in flat.T]).reshape((len(tk),) + x.shape[1:])


# ---------------------------------------------------------------------------------------------
# Cleveland State trial


def csu_foot(kin: csu_leg.LegKinematics, mass: float) -> Segment:
    """Winter's foot of body mass `mass` kg on the filtered markers `kin`, in the segment frame
    (origin at RLM, x along RHEE -> RMT5); `distal` is RMT5."""
    fm, fc, fr = csu_leg.WINTER["foot"]
    lf = kin.length["foot"]
    ankle = kin.ankle_in_foot  # RLM from RHEE in the foot frame (mean)
    return Segment(fm * mass, fm * mass * (fr * lf) ** 2, tuple(np.array([fc * lf, 0.0]) - ankle), tuple(np.array([lf, 0.0]) - ankle))


def csu_layout(kin: csu_leg.LegKinematics) -> dict[str, tuple[float, float]]:
    """Start sphere centres (m, segment frame): heel under RHEE, forefoot under RMT5, toe
    `TOE_AHEAD` ahead of RMT5, each `RADIUS` below its marker."""
    heel = -np.asarray(kin.ankle_in_foot)
    mt5 = np.array([kin.length["foot"], 0.0]) + heel
    return {"heel": (float(heel[0]), float(heel[1] - RADIUS)), "forefoot": (float(mt5[0]), float(mt5[1] - RADIUS)),
            "toe": (float(mt5[0] + TOE_AHEAD), float(mt5[1] - RADIUS))}  # fmt: skip


def csu_stances(trial: PlanarGaitTrial | str | os.PathLike[str] | None = None, mass: float = csu_leg.MASS, cutoff: float = CUTOFF, *,
                margin: float = MARGIN, delay: float = 0.0) -> list[Stance]:  # fmt: skip
    """The complete stances of a CSU trial (path, loaded `PlanarGaitTrial`, or None for the
    embedded one), each from heel strike - `margin` to toe-off + `margin` at the trial's samples:
    markers filtered at `cutoff` Hz (`csu_leg.leg_kinematics`), Winter's foot of `mass` kg, side
    "r" (the trial's markers are the right leg's); the foot's motion `delay` s later than the
    force (linear interpolation between marker samples; see `Stance`). **Raises:** ValueError for a mass <= 0,
    `DataFormatError` for a trial without the CSU markers."""
    if not mass > 0:
        raise ValueError(f"body mass must be positive, got {mass}")
    trial = csu_leg.load_trial(trial) if trial is None or isinstance(trial, (str, os.PathLike)) else trial
    kin = csu_leg.leg_kinematics(trial, cutoff)
    foot = csu_foot(kin, mass)
    t = kin.time
    phi, omega = kin.angle["foot"], kin.rate["foot"]
    arm = rotate(phi, np.asarray(foot.com)[None])
    q = np.column_stack([kin.marker("RLM") + arm, phi])
    qd = np.column_stack([kin.marker("RLM", 1) + omega[:, None] * np.column_stack([-arm[:, 1], arm[:, 0]]), omega])
    fx, fy = (np.asarray(trial.force[:, k], float) for k in (0, 1))
    loaded = np.abs(fy) > 1e-9
    cop = np.divide(np.asarray(trial.moment, float), fy, out=np.zeros_like(fy), where=loaded)
    layout = csu_layout(kin)
    out = []
    ankle_vx = kin.marker("RLM", 1)[:, 0]
    for hs, to in complete_stances(t, fy, t[0] - min(delay, 0.0), t[-1] - max(delay, 0.0), margin):
        rows = (t >= hs - margin - 1e-9) & (t <= to + margin + 1e-9)
        tk = t[rows]
        qk, qdk, vk = (_later(t, x, tk, delay) for x in (q, qd, ankle_vx))
        qk, qdk, belt = _in_belt_frame(tk, qk, qdk, vk, (tk >= hs) & (tk <= to))
        out.append(Stance("r", tk, fy[rows], fx[rows], cop[rows], qk, qdk, belt, hs, to, mass * G, foot, layout, trial.source, delay))
    return out


# ---------------------------------------------------------------------------------------------
# OpenSim trial


def coordinate_splines(sag: SagittalModel, ik_path: str | os.PathLike[str], *, in_degrees: bool | None = None, cutoff: float = CUTOFF, order: int = 4) -> CubicSpline:
    """Cubic spline t (n,) s -> c (n, ncoord) of the model's coordinates (SI) in an IK file,
    zero-lag Butterworth filtered at `cutoff` Hz (none for 0)."""
    coords = read_coordinates(read_storage(ik_path), sag.osim, in_degrees=in_degrees)
    rate = 1.0 / float(np.mean(np.diff(coords.time)))
    values = lowpass(coords.values, rate, cutoff, order) if cutoff else coords.values
    return CubicSpline(coords.time, values, axis=0)


def foot_state(sag: SagittalModel, leg: Leg, spline: CubicSpline, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The foot's centre-of-mass pose q (n, 3) and velocity qd (n, 3) in the lab frame at times t
    (n,) s (central differences of step `FD_STEP` of the coordinate spline)."""
    body = leg.chain[2]
    joint = sag.osim.joint_of(body)
    index = sag.names.index(body)

    def pose(s):
        c = spline(s)
        r, p = sag.kinematics.transforms(c)[joint.child.body]
        ankle = (p + r @ np.asarray(joint.child.translation))[:, :2]
        phi = sag.pose(c)[1][:, index, 2]
        return np.column_stack([ankle + rotate(phi, np.asarray(leg.foot.com)[None]), phi])

    return pose(t), (pose(t + FD_STEP) - pose(t - FD_STEP)) / (2 * FD_STEP)


def foot_forces(sag: SagittalModel, found: Mapping[str, Leg], grf_path: str | os.PathLike[str], spline: CubicSpline,
                external_loads: str | os.PathLike[str] | None = None) -> dict[str, tuple[np.ndarray, np.ndarray]]:  # fmt: skip
    """{side: (time (m,) s, [fx, fy, px] (m, 3) N, N, m)} of each foot's force group in a GRF
    file (see the module docstring for how groups are matched to feet). **Raises:**
    `DataFormatError` naming the file for a file without ground reaction columns, or a foot no
    group can be matched to."""
    from jaxmbd.biomech.external_loads import loads_by_nearest_body

    grf = read_grf(grf_path, external_loads)
    side_of_body = {b: side for side, leg in found.items() for name in leg.chain[2:] for b in sag.bodies[sag.names.index(name)].members}
    sides: dict[str, str] = {}
    for key, g in grf.groups.items():
        by_name = NAMED_SIDES.get(key.lower())
        if g.body is not None:
            if g.body in side_of_body:
                sides[key] = side_of_body[g.body]
        elif by_name is not None and by_name in found:
            sides[key] = by_name
    if len(set(sides.values())) < len(found):
        t = np.asarray(grf.time)
        inside = (t >= spline.x[0]) & (t <= spline.x[-1])
        entries, _ = loads_by_nearest_body(sag, grf_path, t[inside], spline(t[inside]))
        for entry in entries:
            key = next(k for k, g in grf.groups.items() if g.force_identifier == entry.force_identifier)
            side = side_of_body.get(entry.applied_to_body)
            if key not in sides and side is not None and side not in sides.values():
                sides[key] = side
    out = {}
    for key, side in sides.items():
        g = grf.groups[key]
        if side in out:
            raise DataFormatError(grf.source, None, g.force_identifier + "y", f"two force groups for the {side} foot")
        out[side] = (np.asarray(grf.time), np.column_stack([np.asarray(g.force)[:, :2], np.asarray(g.point)[:, 0]]))
    if not out:
        raise DataFormatError(grf.source, None, None, f"no force group of {[g.force_identifier + 'y' for g in grf.groups.values()]} "
                              f"could be matched to a foot of {sag.osim.source}")  # fmt: skip
    return out


def opensim_stances(
    ik: str | os.PathLike[str], grf: str | os.PathLike[str], osim: str | os.PathLike[str], *, in_degrees: bool | None = None,
    cutoff: float = CUTOFF, external_loads: str | os.PathLike[str] | None = None, rate: float = RATE, margin: float = MARGIN,
    delay: float = 0.0,
) -> dict[str, list[Stance]]:  # fmt: skip
    """The complete stances of both feet of an OpenSim gait trial {"r": [Stance, ...], "l": [...]}
    (a side without a matched force group or without a complete stance gets []), each from heel
    strike - `margin` to toe-off + `margin` at `rate` Hz; GRF signals interpolated linearly.
    `in_degrees` overrides the IK file's angle unit; `external_loads` an ExternalLoads xml that
    maps the GRF columns to bodies; the foot's motion `delay` s later than the force (see
    `Stance`). **Raises:** `DataFormatError` naming the file and column
    (see `read_coordinates`, `read_grf`, `foot_forces`), ValueError for a model without legs."""
    model = read_osim(osim)
    sag = SagittalModel(model)
    found = legs(sag)
    spline = coordinate_splines(sag, ik, in_degrees=in_degrees, cutoff=cutoff)
    forces = foot_forces(sag, found, grf, spline, external_loads)
    weight = model.total_mass * G
    out: dict[str, list[Stance]] = {}
    for side, leg in found.items():
        out[side] = []
        if side not in forces:
            continue
        t_grf, f = forces[side]
        for hs, to in complete_stances(t_grf, f[:, 1], float(spline.x[0]) - min(delay, 0.0), float(spline.x[-1]) - max(delay, 0.0), margin):
            t = np.arange(hs - margin, to + margin, 1.0 / rate)
            q, qd = foot_state(sag, leg, spline, t + delay)
            ankle_vx = qd[:, 0] + qd[:, 2] * rotate(q[:, 2], np.asarray(leg.foot.com)[None])[:, 1]
            q, qd, belt = _in_belt_frame(t, q, qd, ankle_vx, (t >= hs) & (t <= to))
            fx, fy, px = (np.interp(t, t_grf, f[:, k]) for k in range(3))
            out[side].append(Stance(side, t, fy, fx, px, q, qd, belt, hs, to, weight, leg.foot, None, os.fspath(ik), delay))
    return out
