"""Ground reactions from foot contact spheres on prescribed real foot motion, fitted.

The foot's motion is prescribed: the IK coordinates of a trial (low-pass filtered as in
`jaxmbd.biomech.gait7_trial`) run through the sagittal chain of the .osim model (pelvis, hip, the moving knee
centre of the knee CustomJoint, ankle) to give each foot's pose and velocity. The trial is on a
treadmill, so the foot's state is taken in the frame of the belt (an inertial frame moving at
the belt velocity, measured as the median ankle velocity in stance), where the ground is still.
Contact spheres are the engine's `GroundContact` elements on a one-body foot model
(`foot_model`): circles fixed in the foot (points from its centre of mass, m), whose normal
force (Hunt-Crossley by default) and smooth Coulomb friction are evaluated on the prescribed
states; the foot's GRF is their sum and the centre of pressure the vertical-force weighted x of
their contact points.

`fit_grf` adjusts the spheres' positions and stiffnesses, the exponent, damping, friction,
smoothing velocity and ground height (inside physical boxes) by Levenberg-Marquardt so that one
stance's predicted vertical and anterior-posterior GRF track the measured ones, and reports
Pearson r and RMS (% body weight) on that stance and on the other foot's stance, never seen by
the fit. Inverse kinematics places the two feet at heights that differ by millimetres, which a
stiff contact turns into large forces: the held-out foot is first levelled (`level`) from its
kinematics alone.
"""

import dataclasses
import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import numpy.typing as npt
from jaxtyping import Array, ArrayLike, Float
from scipy.interpolate import CubicSpline

from jaxmbd import GroundContact, Model, ModelBuilder
from jaxmbd.datasets import gait_events, lowpass, read_storage
from jaxmbd.datasets import OsimModel, read_osim
from jaxmbd.biomech.gait7 import COORDINATES, Segment, segments_from_osim
from jaxmbd.geometry import rotate

from ..optimize import least_squares
from ..params import Parameter, ParameterSet
from ..result import FitResult

#: Sphere centres {name: (x, y) m} in the foot's segment frame.
Spheres = Mapping[str, tuple[float, float]]

G = 9.80665
# Normal force law and IK low-pass cutoff (Hz) of the default fit: chosen on the training stance
# only (lowest training cost of hunt-crossley / lankarani-nikravesh / flores at 6 and 12 Hz; see
# docs/contact-fitting.md). 12 Hz keeps the heel-strike rise that 6 Hz smooths away.
LAW = "flores"
CUTOFF = 12.0
# Evaluation rate (Hz): every third sample of the 600 Hz force plates.
RATE = 200.0
# Time kept before heel strike and after toe-off (s), so that force predicted in swing costs.
MARGIN = 0.04
# Time step of the central differences of the (spline) foot positions (s).
FD_STEP = 1e-5
# Start layout in the foot segment frame (m, origin at the ankle, OpenSim talus axes): heel under
# the calcaneus, forefoot under the metatarsal heads, toe under the toe tips; each sphere's height
# is then set so that it sinks START["depth"] at its lowest in the training stance.
SPHERES = {"heel": (-0.045, -0.06), "forefoot": (0.13, -0.06), "toe": (0.20, -0.05)}
RADIUS = 0.03
# Start values: stiffness N/m^n, exponent n, Hunt-Crossley damping chi s/m (restitution for LN
# and Flores), friction coefficient, smoothing velocity m/s, ground height m (the force plate's
# py), depth m.
START = {"stiffness": 2e5, "exponent": 1.5, "damping": 1.0, "restitution": 0.5, "mu": 0.5, "smoothing": 0.05, "ground_height": -0.0075, "depth": 0.01}
# Multi-start of `fit_grf` (overrides of START; the lowest training cost is kept): the default
# start and a softer, deeper one.
STARTS = ({}, {"stiffness": 2e4, "exponent": 1.2, "depth": 0.02})
# Boxes that keep the fit physical: ground height (m, the plate's py +- 1 cm), exponent, friction
# coefficient, smoothing velocity (m/s) and each sphere's height (m) about the height at which it
# just touches at its lowest in the training stance (it may sink 3 cm, plus the ground's range);
# prior sd (m) of the spheres' positions along the foot about the start layout.
GROUND_BOX = (-0.0175, 0.0025)
EXPONENT_BOX = (1.0, 3.0)
MU_BOX = (0.0, 1.5)
SMOOTHING_BOX = (0.005, 0.5)
SINK_BOX = (-0.03, 0.01)
POSITION_SD = 0.03
POSITION_BOX = None
# Shared force-law leaves of all contacts, fitted as one parameter each.
SHARED = ("exponent", "damping", "mu", "smoothing", "ground_height")


@dataclasses.dataclass(frozen=True)
class Stance:
    """One foot's stance: `time` (n,) s; measured `fy`, `fx` (n,) N (vertical, AP) and `cop` (n,)
    m (lab frame); the foot's centre-of-mass state `q`, `qd` (n, 3) [x, y, phi] m, rad and m/s,
    rad/s in the belt frame, which moves at `belt_velocity` m/s and coincides with the lab at
    time[0]; `heel_strike`, `toe_off` s; `body_weight` N; `side` "r"/"l"; `foot` the foot's
    `Segment` (mass, inertia, centre of mass in its segment frame)."""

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


def coordinate_splines(ik_path: str | os.PathLike[str], cutoff: float = 6.0, order: int = 4) -> dict[str, CubicSpline]:
    """Cubic splines of the IK coordinates (rad, m), zero-lag Butterworth filtered at `cutoff` Hz."""
    ik = read_storage(ik_path)
    rate = 1.0 / float(np.mean(np.diff(ik.time)))
    out = {}
    for c in COORDINATES:
        v = ik.data[:, ik.columns.index(c)]
        if ik.in_degrees and c not in ("pelvis_tx", "pelvis_ty"):
            v = np.deg2rad(v)
        out[c] = CubicSpline(ik.time, lowpass(v, rate, cutoff, order) if cutoff else v)
    return out


def foot_pose(osim: OsimModel, splines: Mapping[str, CubicSpline], side: str, t: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Ankle position (n, 2) m and foot angle (n,) rad at times t (n,) through the sagittal chain
    of `osim` with its moving knee centre."""
    c = {k: splines[k](t) for k in COORDINATES}
    hip_j, knee_j, ankle_j = (osim.joints[f"{j}_{side}"] for j in ("hip", "knee", "ankle"))
    tilt = c["pelvis_tilt"]
    hip = np.stack([c["pelvis_tx"], c["pelvis_ty"]], -1) + rotate(tilt, np.asarray(hip_j.parent.translation[:2]))
    a_thigh = tilt + c[f"hip_flexion_{side}"]
    theta = c[f"knee_angle_{side}"]
    knee_local = np.array([knee_j.parent.translation[:2] + knee_j.translation(x)[:2] for x in theta]) - hip_j.child.translation[:2]
    knee = hip + rotate(a_thigh, knee_local)
    a_shank = a_thigh + theta
    ankle = knee + rotate(a_shank, np.asarray(ankle_j.parent.translation[:2]) - knee_j.child.translation[:2])
    return ankle - ankle_j.child.translation[:2], a_shank + c[f"ankle_angle_{side}"]


def foot_state(
    osim: OsimModel, splines: Mapping[str, CubicSpline], side: str, t: np.ndarray, com: npt.ArrayLike
) -> tuple[np.ndarray, np.ndarray]:
    """Centre-of-mass pose q (n, 3) and velocity qd (n, 3) of the foot (central differences of
    step `FD_STEP` of the spline chain) in the lab frame."""
    def pose(s):
        ankle, phi = foot_pose(osim, splines, side, s)
        return np.column_stack([ankle + rotate(phi, np.asarray(com)[None]), phi])

    return pose(t), (pose(t + FD_STEP) - pose(t - FD_STEP)) / (2 * FD_STEP)


def load_trial(
    folder: str | os.PathLike[str], *, cutoff: float = CUTOFF, order: int = 4, rate: float = RATE, margin: float = MARGIN
) -> dict[str, list[Stance]]:
    """The complete stances of both feet in OpenSim's subject01 walk (or a folder with the same
    files): {"r": [Stance, ...], "l": [...]}, each from heel strike - margin to toe-off + margin."""
    osim = read_osim(os.path.join(folder, "subject01.osim"))
    splines = coordinate_splines(os.path.join(folder, "subject01_walk_IK.mot"), cutoff, order)
    grf = read_storage(os.path.join(folder, "subject01_walk_grf.mot"))
    col = lambda name: grf.data[:, grf.columns.index(name)]
    t_ik = splines["pelvis_tx"].x
    weight = sum(b.mass for b in osim.bodies.values()) * G
    out = {}
    for side, prefix in (("r", ""), ("l", "1_")):
        foot = segments_from_osim(osim, side).foot
        com = np.asarray(foot.com, float)
        fy = col(prefix + "ground_force_vy")
        events = gait_events(grf.time, fy)
        stances = []
        for hs in events.heel_strikes:
            later = events.toe_offs[events.toe_offs > hs]
            if not later.size or hs - margin < t_ik[0] or later[0] + margin > t_ik[-1]:
                continue
            t = np.arange(hs - margin, later[0] + margin, 1.0 / rate)
            q, qd = foot_state(osim, splines, side, t, com)
            ankle_vx = qd[:, 0] + qd[:, 2] * rotate(q[:, 2], com[None])[:, 1]
            belt = float(np.median(ankle_vx[(t >= hs) & (t <= later[0])]))
            q[:, 0] -= belt * (t - t[0])
            qd[:, 0] -= belt
            fx, px = (np.interp(t, grf.time, col(prefix + f"ground_force_{c}")) for c in ("vx", "px"))
            stances.append(Stance(
                side, t, np.interp(t, grf.time, fy), fx, px, q, qd, belt,
                float(hs), float(later[0]), weight, foot,
            ))  # fmt: skip
        out[side] = stances
    return out


def contacts(model: Model) -> list[GroundContact]:
    """The model's `GroundContact` elements, in order."""
    return [f for f in model.forces if isinstance(f, GroundContact)]


def _augmented(v):
    return jnp.concatenate([jnp.zeros((1, 3)), v[None]], axis=0)


def _along(method, q, qd):
    """`method`(augmented q, qd) vmapped over the rows of q, qd (n, 3)."""
    return jax.vmap(lambda a, b: method(_augmented(a), _augmented(b)))(q, qd)


def contact_states(model: Model, stance: Stance) -> list[Any]:
    """Per contact: `ContactKinematics` with (n,)-leading leaves along the prescribed motion."""
    q, qd = jnp.asarray(stance.q), jnp.asarray(stance.qd)
    return [_along(f.kinematics, q, qd) for f in contacts(model)]


def foot_model(
    stance: Stance,
    spheres: Spheres | None = None,
    *,
    radius: float = RADIUS,
    law: str = LAW,
    friction: str = "tanh",
    start: Mapping[str, float] | None = None,
) -> tuple[Model, dict[str, float]]:
    """The stance's foot as one free body with a `GroundContact` per sphere {name: (x, y) m in the segment frame}
    (default `SPHERES`), each sphere's height set so that it sinks `start["depth"]` at its lowest
    in `stance`. Returns (model, touch {name: y m from the centre of mass at which it would just
    touch})."""
    start = {**START, **(start or {})}
    spheres = SPHERES if spheres is None else spheres
    damping = start["damping"] if law == "hunt-crossley" else start["restitution"]
    mb = ModelBuilder(gravity=(0.0, -G))
    mb.body("foot", stance.foot.mass, stance.foot.izz, stance.q[0], stance.qd[0])
    touch = {}
    for name, p in spheres.items():
        point = np.asarray(p, float) - stance.com
        low = np.min((stance.q[:, :2] + rotate(stance.q[:, 2], point[None]))[stance.in_stance, 1])
        touch[name] = float(point[1] - (low - start["ground_height"] - radius))
        mb.ground_contact(
            "foot", (point[0], touch[name] - start["depth"]), radius, start["stiffness"], start["exponent"], law, damping,
            start["mu"], start["smoothing"], friction, start["ground_height"], name=name,
        )  # fmt: skip
    return mb.build(), touch


def approach_velocity(depth: Float[Array, " n"], rate: Float[Array, " n"]) -> Float[Array, ""]:
    """Penetration rate () m/s when `depth` (n,) first crosses zero, linearly interpolated between
    the two samples around the crossing (differentiable in depth and rate); 0 if never."""
    inside = depth > 0
    i = jnp.maximum(jnp.argmax(inside), 1)
    d0, d1 = depth[i - 1], depth[i]
    w = jnp.clip(d0 / jnp.where(d0 != d1, d0 - d1, 1.0), 0.0, 1.0)
    return jnp.where(jnp.any(inside), rate[i - 1] + w * (rate[i] - rate[i - 1]), 0.0)


def predict(model: Model, stance: Stance) -> dict[str, Array | np.ndarray]:
    """Predicted GRF along the stance: dict `fy`, `fx` (n,) N, `cop` (n,) m lab frame (meaningful
    where fy > 0) and `normal` (n, ncontact) N. LN and Flores contacts get the approach velocity
    of their first touch in the prescribed motion."""
    q, qd = jnp.asarray(stance.q), jnp.asarray(stance.qd)
    forces, points = [], []
    for f, k in zip(contacts(model), contact_states(model, stance)):
        if f.needs_memory:
            f = eqx.tree_at(lambda e: e.approach_velocity, f, approach_velocity(k.depth, k.rate))
        force, point = _along(f.force_on_body, q, qd)
        forces.append(force)
        points.append(point)
    force, point = jnp.stack(forces, 1), jnp.stack(points, 1)
    fy = jnp.sum(force[..., 1], axis=1)
    cop = jnp.sum(force[..., 1] * point[..., 0], axis=1) / jnp.maximum(fy, 1e-9)
    return {"fy": fy, "fx": jnp.sum(force[..., 0], axis=1), "cop": stance.lab_x(cop), "normal": force[..., 1]}


def _shared(field):
    def set_(model, value):
        n = len(contacts(model))
        return eqx.tree_at(lambda m: [getattr(c, field) for c in contacts(m)], model, [jnp.asarray(value, float)] * n)

    return set_


def default_parameters(
    model: Model, touch: Mapping[str, float], free: Sequence[str] | None = None, shared_stiffness: bool = False
) -> list[Parameter]:
    """The free parameters: per contact the point's x (m, prior sd `POSITION_SD` about the
    start), y (m, box `SINK_BOX` about its touching height) and stiffness (log); shared by all
    contacts the exponent, damping (log; restitution in a (0, 1) box), mu, smoothing and ground
    height (boxes). `free` keeps only the named ones (labels `heel.x`, `contact.mu`, ...)."""
    params = []
    for f in contacts(model):
        n, x = f.name, float(f.point[0])
        params += [
            Parameter(f"forces.{n}.point[0]", unit="m", prior=(x, POSITION_SD), name=f"{n}.x")
            if POSITION_BOX is None
            else Parameter(f"forces.{n}.point[0]", ("box", x - POSITION_BOX, x + POSITION_BOX), unit="m", name=f"{n}.x"),
            Parameter(f"forces.{n}.point[1]", ("box", touch[n] + SINK_BOX[0], touch[n] + SINK_BOX[1]), unit="m", name=f"{n}.y"),
        ]
        if not shared_stiffness:
            params.append(Parameter(f"forces.{n}.stiffness", "log", unit="N/m^n", name=f"{n}.stiffness"))
    first = contacts(model)[0]
    lnf = first.needs_memory
    boxes = {"exponent": ("box", *EXPONENT_BOX), "damping": ("box", 0.0, 1.0) if lnf else "log", "mu": ("box", *MU_BOX), "smoothing": ("box", *SMOOTHING_BOX), "ground_height": ("box", *GROUND_BOX)}
    units = {"exponent": "", "damping": "" if lnf else "s/m", "mu": "", "smoothing": "m/s", "ground_height": "m"}
    if shared_stiffness:
        params.append(Parameter("contact.stiffness", "log", float(first.stiffness), "N/m^n", setter=_shared("stiffness")))
    for field in SHARED:
        params.append(Parameter(f"contact.{field}", boxes[field], float(getattr(first, field)), units[field], setter=_shared(field)))
    labels = [p.label for p in params]
    free = labels if free is None else free
    unknown = sorted(set(free) - set(labels))
    if unknown:
        raise ValueError(f"unknown free parameters {unknown}; the GRF problem has {labels}")
    return [p for p in params if p.label in free]


def metrics(predicted: npt.ArrayLike, measured: npt.ArrayLike, body_weight: float) -> dict[str, float]:
    """Pearson r and RMS difference (% body weight) of two force curves (n,)."""
    predicted, measured = np.asarray(predicted), np.asarray(measured)
    rms = float(np.sqrt(np.mean((predicted - measured) ** 2)))
    return {"r": float(np.corrcoef(predicted, measured)[0, 1]), "rms_bw_pct": 100.0 * rms / body_weight}


def grf_residuals(model: Model, stance: Stance, ap_weight: float = 1.0) -> Float[Array, " 2n"]:
    """(2n,) vertical and weighted AP force errors / body weight / sqrt(n)."""
    p = predict(model, stance)
    scale = stance.body_weight * math.sqrt(stance.time.shape[0])
    return jnp.concatenate([(p["fy"] - stance.fy) / scale, ap_weight * (p["fx"] - stance.fx) / scale])


def level(stance: Stance, reference: Stance, model: Model, rotate: bool = False) -> Stance:
    """`stance` with its foot raised by the mean difference (m) of the contacts' deepest
    penetration in stance between it and `reference`: the foot height calibrated from the
    kinematics alone (no force data). With `rotate` (and >= 2 contacts) the foot is also turned
    about its centre of mass by the constant angle that, with the raise, best matches (least
    squares) each contact's deepest penetration to the reference's."""
    def deepest(s):
        out = []
        for k in contact_states(model, s):
            d = np.asarray(k.depth)
            i = int(np.argmax(np.where(s.in_stance, d, -np.inf)))
            out.append((d[i], float(np.asarray(k.point)[i, 0]) - s.q[i, 0]))
        return np.array(out)

    here, there = deepest(stance), deepest(reference)
    q = stance.q.copy()
    if rotate and len(here) > 1:
        a = np.column_stack([np.ones(len(here)), here[:, 1]])
        dy, dphi = np.linalg.lstsq(a, here[:, 0] - there[:, 0], rcond=None)[0]
        q[:, 1] += float(dy)
        q[:, 2] += float(dphi)
    else:
        q[:, 1] += float(np.mean(here[:, 0] - there[:, 0]))
    return dataclasses.replace(stance, q=q)


def evaluate(model: Model, train: Stance, heldout: Stance) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, dict[str, Any]]]:
    """Predicted curves {tag: predict(...)} and {train|heldout: {vertical|ap: metrics, cop_rms_m}}
    (centre of pressure RMS over the samples with measured fy > 20 % body weight)."""
    curves, report = {}, {}
    for tag, s in (("train", train), ("heldout", heldout)):
        p = {k: np.asarray(v) for k, v in predict(model, s).items()}
        curves[tag] = p
        loaded = s.fy > 0.2 * s.body_weight
        cop = float(np.sqrt(np.mean((p["cop"] - s.cop)[loaded] ** 2)))
        report[tag] = {"vertical": metrics(p["fy"], s.fy, s.body_weight), "ap": metrics(p["fx"], s.fx, s.body_weight), "cop_rms_m": cop}
    return curves, report


@dataclasses.dataclass
class GrfFit:
    """`result` (`FitResult`), `params` (`ParameterSet`), the fitted foot `model`, the `train`
    and (levelled) `heldout` stances, the predicted `curves` and the `report` (see `evaluate`)."""

    result: FitResult
    params: ParameterSet
    model: Model
    train: Stance
    heldout: Stance
    curves: dict
    report: dict


def fit_grf(
    train: Stance,
    heldout: Stance,
    *,
    spheres: Spheres | None = None,
    radius: float | None = None,
    law: str = LAW,
    friction: str = "tanh",
    start: dict[str, float] | Sequence[Mapping[str, float]] | None = None,
    free: Sequence[str] | None = None,
    ap_weight: float = 1.0,
    max_iter: int = 150,
    levelled: bool = True,
    rotate: bool = False,
    shared_stiffness: bool = False,
    progress: bool = False,
) -> GrfFit:
    """Fit the foot contacts to `train`'s measured vertical and AP GRF (Levenberg-Marquardt with
    the position priors) from `foot_model(train, spheres, ...)` and evaluate them on `heldout`
    (levelled to `train` first unless `levelled` is False; `rotate`: see `level`).

    `start`: overrides of `START` (dict), or a list of them for a multi-start that keeps the fit
    of lowest training cost (default `STARTS`); the held-out stance plays no part in the choice.
    `shared_stiffness`: one stiffness for all spheres instead of one each."""
    starts = STARTS if start is None else [start] if isinstance(start, dict) else list(start)
    best = None
    for overrides in starts:
        model, touch = foot_model(train, spheres, radius=RADIUS if radius is None else radius, law=law, friction=friction, start=overrides)
        params = ParameterSet(model, default_parameters(model, touch, free, shared_stiffness))

        def residuals(z, params=params):
            return jnp.concatenate([grf_residuals(params.apply(None, z), train, ap_weight), params.prior_residuals(z)])

        result = least_squares(jax.jit(residuals), params, max_iter=max_iter, progress=progress, data_rows=2 * train.time.shape[0])
        cost = float(np.sum(np.asarray(result.residuals) ** 2))
        if best is None or cost < best[0]:
            best = (cost, result, params)
    if best is None:
        raise ValueError("fit_grf: no start values (start=[])")
    _, result, params = best
    fitted = params.apply(None, jnp.asarray(result.z))
    heldout = level(heldout, train, fitted, rotate) if levelled else heldout
    curves, report = evaluate(fitted, train, heldout)
    return GrfFit(result, params, fitted, train, heldout, curves, report)
