"""Ground reactions from whole-body kinematics alone: the momentum balance of every body of an
OpenSim model, split between the feet by the gait events of the kinematics.

The total ground reaction on a body whose only external loads are gravity and the ground is
F = M (a_com - g), M the total mass and a_com the acceleration of the whole-body centre of mass
(all bodies, 3-D, from the model's own kinematics; `momentum_ground_reaction`). With one foot on
the ground it is that foot's reaction. Over double support the trailing foot's reaction is the
total at the leading foot's heel strike, falling linearly to 0 at its own toe-off, and the leading
foot has the rest (`support_split`: Ren et al. 2008's smooth transition assumption; the linear
fall had a lower training error than a cubic smoothstep and than sharing the current total on
OpenSim's subject01 walk, docs/contact-fitting.md). Heel strikes and toe-offs come from the kinematics too
(`kinematic_events`, Zeni et al. 2008): a heel strike where the heel is furthest in front of the
pelvis (plus `strike_delay`: the heel is furthest forward a little before it lands;
`jaxmbd.fitting.problems.momentum_grf` fits it on one stance), a toe-off where the toe is
furthest behind it. No force data enters: the reactions are a prediction, to compare with a
force plate or to use where there is none.
"""

import dataclasses
from collections.abc import Callable, Mapping

import numpy as np
import numpy.typing as npt
from scipy.signal import find_peaks

from jaxmbd.datasets import GaitEvents

from .legs import Leg
from .opensim_kinematics import ModelKinematics

#: Low-pass cutoff (Hz) of the coordinates for the centre-of-mass acceleration (Winter's 6 Hz for gait).
CUTOFF = 6.0
#: Central-difference step (s) of the centre-of-mass acceleration along the coordinate spline.
STEP = 1e-3
#: Rate (Hz) at which the kinematic events are searched; least time (s) between two events of a
#: kind and least prominence (m) of the heel's or toe's excursion about the pelvis.
EVENT_RATE = 600.0
EVENT_SPACING = 0.35
EVENT_PROMINENCE = 0.05


def _com_in_ground(kin: ModelKinematics, name: str, transform: tuple) -> np.ndarray:
    """Body `name`'s centre of mass (..., 3) m in ground for its (R, origin) `transform`."""
    r, p = transform
    return p + np.einsum("...ij,j->...i", r, np.asarray(kin.osim.bodies[name].com, float))


def centre_of_mass(kin: ModelKinematics, c: npt.ArrayLike) -> np.ndarray:
    """The whole-body centre of mass (..., 3) m in ground of coordinates c (..., ncoord)."""
    c = np.asarray(c, float)
    transforms = kin.transforms(c)
    total, moment = 0.0, np.zeros(c.shape[:-1] + (3,))
    for name in kin.bodies:
        mass = kin.osim.bodies[name].mass
        moment += mass * _com_in_ground(kin, name, transforms[name])
        total += mass
    if not total > 0:
        raise ValueError(f"{kin.osim.source}: the bodies have no mass")
    return moment / total


def body_accelerations(kin: ModelKinematics, spline: Callable[[np.ndarray], np.ndarray], t: npt.ArrayLike) -> dict[str, np.ndarray]:
    """{body: acceleration of its centre of mass minus gravity, a - g (n, 3) m/s^2} at times t
    (n,) s along the coordinate trajectory `spline` (t (n,) -> c (n, ncoord), SI); central
    differences of step `STEP`. m (a - g) summed over the bodies is the ground reaction."""
    t = np.asarray(t, float)
    frames = [kin.transforms(spline(t + k * STEP)) for k in (-1, 0, 1)]
    gravity = np.asarray(kin.osim.gravity, float)
    out = {}
    for name in kin.bodies:
        x = [_com_in_ground(kin, name, f[name]) for f in frames]
        out[name] = (x[0] - 2 * x[1] + x[2]) / STEP**2 - gravity
    return out


def momentum_moment(kin: ModelKinematics, spline: Callable[[np.ndarray], np.ndarray], t: npt.ArrayLike) -> np.ndarray:
    """Moment (n, 3) N m about the ground origin of the total ground reaction at times t (n,) s:
    the sum over the bodies of c x m (a - g) + dH/dt, c the centre of mass, H = R I R^T omega its
    angular momentum about it (omega from dR/dt R^T; derivatives by central differences of step
    `STEP`)."""
    t = np.asarray(t, float)
    frames = [kin.transforms(spline(t + k * STEP)) for k in (-2, -1, 0, 1, 2)]
    gravity = np.asarray(kin.osim.gravity, float)
    total = np.zeros((t.shape[0], 3))
    for name in kin.bodies:
        body = kin.osim.bodies[name]
        inertia = np.asarray(body.inertia_matrix, float)
        x = [_com_in_ground(kin, name, f[name]) for f in frames]
        acceleration = (x[1] - 2 * x[2] + x[3]) / STEP**2

        def spin(k):  # H at frame k from the rotation's central difference
            r = frames[k][name][0]
            w = (frames[k + 1][name][0] - frames[k - 1][name][0]) / (2 * STEP) @ np.swapaxes(r, -1, -2)
            omega = np.stack([w[..., 2, 1], w[..., 0, 2], w[..., 1, 0]], axis=-1)
            return np.einsum("...ij,jk,...lk,...l->...i", r, inertia, r, omega)

        total += np.cross(x[2], body.mass * (acceleration - gravity)) + (spin(3) - spin(1)) / (2 * STEP)
    return total


def momentum_ground_reaction(kin: ModelKinematics, spline: Callable[[np.ndarray], np.ndarray], t: npt.ArrayLike) -> np.ndarray:
    """Total ground reaction F = M (a_com - g) = sum of m (a - g) over the bodies (n, 3) N in
    ground at times t (n,) s, along the coordinate trajectory `spline` (`body_accelerations`)."""
    accelerations = body_accelerations(kin, spline, t)
    return np.sum([kin.osim.bodies[name].mass * a for name, a in accelerations.items()], axis=0)


def zeni_events(time: npt.ArrayLike, heel_x: npt.ArrayLike, toe_x: npt.ArrayLike, pelvis_x: npt.ArrayLike) -> GaitEvents:
    """Heel strikes and toe-offs (s) of one foot from its kinematics alone (Zeni et al. 2008): a
    heel strike where the heel is farthest ahead of the pelvis, a toe-off where the toe is
    farthest behind it, along the direction the pelvis travels (+x on a treadmill); peaks at
    least `EVENT_SPACING` s apart and `EVENT_PROMINENCE` m high. Samples (n,) s and m."""
    t = np.asarray(time, float)
    pelvis_x = np.asarray(pelvis_x, float)
    forward = -1.0 if float(pelvis_x[-1] - pelvis_x[0]) < -0.5 else 1.0
    rate = (t.size - 1) / (t[-1] - t[0])
    spacing = max(1, int(EVENT_SPACING * rate))
    strikes, _ = find_peaks(forward * (np.asarray(heel_x, float) - pelvis_x), distance=spacing, prominence=EVENT_PROMINENCE)
    offs, _ = find_peaks(-forward * (np.asarray(toe_x, float) - pelvis_x), distance=spacing, prominence=EVENT_PROMINENCE)
    return GaitEvents(t[strikes], t[offs], float("nan"), EVENT_SPACING)


def kinematic_events(kin: ModelKinematics, legs: Mapping[str, Leg], spline: Callable[[np.ndarray], np.ndarray], t0: float, t1: float,
                     strike_delay: float = 0.0) -> dict[str, GaitEvents]:  # fmt: skip
    """{side: `GaitEvents`} of each leg in t0-t1 s (`zeni_events` of the heel and toe bodies'
    origins and the root body's, sampled at `EVENT_RATE`), the heel strikes moved by
    `strike_delay` s (the heel is farthest forward a little before the foot lands)."""
    t = np.arange(t0, t1 + 0.5 / EVENT_RATE, 1.0 / EVENT_RATE)
    transforms = kin.transforms(spline(t))
    pelvis = transforms[kin.bodies[0]][1][:, 0]
    out = {}
    for side, leg in legs.items():
        e = zeni_events(t, transforms[leg.heel][1][:, 0], transforms[leg.toe][1][:, 0], pelvis)
        out[side] = dataclasses.replace(e, heel_strikes=e.heel_strikes + strike_delay)
    return out


def _stance_intervals(events: GaitEvents, t0: float, t1: float) -> list[tuple[float, float]]:
    """[(heel strike, toe-off)] s of one foot: each strike to the next toe-off, a toe-off before
    the first strike from t0, a strike after the last toe-off to t1."""
    marks = sorted([(float(s), "hs") for s in events.heel_strikes] + [(float(o), "to") for o in events.toe_offs])
    out, start = [], t0 if marks and marks[0][1] == "to" else None
    for time, kind in marks:
        if kind == "hs" and start is None:
            start = time
        elif kind == "to" and start is not None:
            out.append((start, time))
            start = None
    if start is not None:
        out.append((start, t1))
    return out


@dataclasses.dataclass(frozen=True)
class Split:
    """How one foot's reaction follows from the total F(t): `own` (n,) F(t) + `carried` (n,)
    F(`strike` (n,) s), at each sample."""

    own: np.ndarray
    carried: np.ndarray
    strike: np.ndarray

    def apply(self, total: np.ndarray, at_strike: np.ndarray) -> np.ndarray:
        """The foot's reaction (n, k) from the total at the samples and at `strike`, both (n, k)."""
        return self.own[:, None] * total + self.carried[:, None] * at_strike


def support_split(t: npt.ArrayLike, events: Mapping[str, GaitEvents]) -> dict[str, Split]:
    """{side: `Split`} of the total ground reaction at times t (n,) s (the smooth transition
    assumption of Ren et al. 2008, with a linear fall): one foot in stance carries the total, no
    foot nothing (flight); over double support the trailing foot's reaction is the total at the
    leading foot's heel strike falling linearly to 0 at its own toe-off, F(t_hs) (1 - s), and
    the leading foot has the rest, F(t) - F(t_hs) (1 - s)."""
    t = np.asarray(t, float)
    t0, t1 = float(t.min()), float(t.max())
    intervals = {side: _stance_intervals(e, t0 - 10.0, t1 + 10.0) for side, e in events.items()}
    out = {side: Split(np.zeros_like(t), np.zeros_like(t), t.copy()) for side in events}
    for k, tk in enumerate(t):
        on = {side: next(((a, b) for a, b in iv if a <= tk <= b), None) for side, iv in intervals.items()}
        standing = {side: ab for side, ab in on.items() if ab is not None}
        if len(standing) == 1:
            out[next(iter(standing))].own[k] = 1.0
        elif len(standing) >= 2:
            (trail, (_, trail_off)), (lead, (lead_strike, _)) = sorted(standing.items(), key=lambda s: s[1][0])[:2]
            rest = 1.0 - np.clip((tk - lead_strike) / max(trail_off - lead_strike, 1e-9), 0.0, 1.0)
            out[trail].carried[k], out[lead].own[k], out[lead].carried[k] = rest, 1.0, -rest
            out[trail].strike[k] = out[lead].strike[k] = lead_strike
    return out


@dataclasses.dataclass(frozen=True)
class FootReactions:
    """`time` (n,) s, `total` (n, 3) N (M (a_com - g)), per side its `split` and `force` (n, 3)
    N, and the kinematic `events` per side."""

    time: np.ndarray
    total: np.ndarray
    split: dict[str, Split]
    force: dict[str, np.ndarray]
    events: dict[str, GaitEvents]


def foot_reactions(kin: ModelKinematics, legs: Mapping[str, Leg], spline: Callable[[np.ndarray], np.ndarray], t: npt.ArrayLike,
                   span: tuple[float, float], strike_delay: float = 0.0) -> FootReactions:  # fmt: skip
    """Each foot's ground reaction at times t (n,) s predicted from the kinematics alone (see the
    module docstring); events searched over `span` (t0, t1) s, the coordinate spline's range,
    heel strikes delayed by `strike_delay` s (`kinematic_events`)."""
    t = np.asarray(t, float)
    total = momentum_ground_reaction(kin, spline, t)
    events = kinematic_events(kin, legs, spline, *span, strike_delay=strike_delay)
    split = support_split(t, events)
    force = {side: sp.apply(total, momentum_ground_reaction(kin, spline, sp.strike)) for side, sp in split.items()}
    return FootReactions(t, total, split, force, events)


def centres_of_pressure(kin: ModelKinematics, legs: Mapping[str, Leg], spline: Callable[[np.ndarray], np.ndarray], t: npt.ArrayLike,
                        split: Mapping[str, Split]) -> dict[str, np.ndarray]:  # fmt: skip
    """{side: centre of pressure x (n,) m in ground} at times t (n,) s on a ground at height 0:
    in single support where the momentum balance puts it, M_z / F_y (`momentum_moment`,
    `momentum_ground_reaction`); over double support at the trailing foot's toe body's origin
    (push-off under the toes) and the leading foot's heel body's origin (it has just landed);
    NaN off the ground."""
    t = np.asarray(t, float)
    force, moment = momentum_ground_reaction(kin, spline, t), momentum_moment(kin, spline, t)
    single = moment[:, 2] / np.where(np.abs(force[:, 1]) > 1e-9, force[:, 1], np.nan)
    transforms = kin.transforms(spline(t))
    out = {}
    for side, sp in split.items():
        trailing, leading = (sp.own == 0) & (sp.carried > 0), (sp.own == 1) & (sp.carried < 0)
        x = np.where((sp.own == 1) & (sp.carried == 0), single, np.nan)
        x = np.where(trailing, transforms[legs[side].toe][1][:, 0], x)
        out[side] = np.where(leading, transforms[legs[side].heel][1][:, 0], x)
    return out
