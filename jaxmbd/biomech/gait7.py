"""The 7-body sagittal gait model (seed 003): HAT, and thigh, shank and foot of each leg.

Bodies: `hat` (pelvis with the torso welded at a fixed lumbar angle), `thigh_r`, `shank_r`,
`foot_r`, `thigh_l`, `shank_l`, `foot_l`: 21 coordinates. Six revolute joints (hips, knees,
ankles) and nine drivers (pelvis x, y of the pelvis origin and pelvis tilt; hip, knee and ankle
relative angles of each leg) leave zero degrees of freedom.

Frames and signs follow OpenSim's gait models: x forward, y up, angles counter-clockwise (about
+z). Each body's angle phi is the angle of its OpenSim segment frame (femur, tibia, talus), so
the drivers are exactly the OpenSim coordinates: `hip_flexion = phi_thigh - phi_hat`,
`knee_angle = phi_shank - phi_thigh` (flexion negative), `ankle_angle = phi_foot - phi_shank`
(dorsiflexion positive), `pelvis_tilt = phi_hat`. A driver's reaction
(`Solution.driver_reactions`) is then the generalized force of that OpenSim coordinate:
`knee_angle_r_moment` etc. in N m, `pelvis_tx_force` N.

Segment geometry is given per segment in its OpenSim frame (origin at the proximal joint):
centre of mass, distal joint point, mass and Izz about the centre of mass; `segments_from_osim`
reads it from an .osim model (lumping talus, calcaneus and toes into the foot and pelvis with
torso into the HAT by the parallel-axis theorem), `segments_winter` from anthropometric fractions.
"""

import dataclasses

import numpy as np

from jaxmbd import Constant, ModelBuilder
from jaxmbd.geometry import rotate

SIDES = ("r", "l")
COORDINATES = (
    "pelvis_tilt", "pelvis_tx", "pelvis_ty",
    "hip_flexion_r", "knee_angle_r", "ankle_angle_r",
    "hip_flexion_l", "knee_angle_l", "ankle_angle_l",
)  # fmt: skip
BODIES = ("hat", "thigh_r", "shank_r", "foot_r", "thigh_l", "shank_l", "foot_l")


@dataclasses.dataclass(frozen=True)
class Segment:
    """mass kg, izz kg m^2 about the centre of mass, com (2,) and distal (2,) joint point m in the
    segment frame whose origin is the proximal joint (for the HAT: the pelvis origin, and
    `distal` is the hip centre)."""

    mass: float
    izz: float
    com: tuple
    distal: tuple


@dataclasses.dataclass(frozen=True)
class Gait7Segments:
    hat: Segment
    thigh: Segment
    shank: Segment
    foot: Segment

    @property
    def total_mass(self):
        return self.hat.mass + 2 * (self.thigh.mass + self.shank.mass + self.foot.mass)


def lump(parts) -> tuple[float, float, np.ndarray]:
    """Combine rigid parts [(mass, izz, com (2,))] in one frame: (mass, izz about the combined
    centre of mass, com) by the parallel-axis theorem."""
    m = sum(p[0] for p in parts)
    com = sum(p[0] * np.asarray(p[2], float) for p in parts) / m
    izz = sum(p[1] + p[0] * float(np.sum((np.asarray(p[2], float) - com) ** 2)) for p in parts)
    return m, izz, np.asarray(com)


def segments_from_osim(osim, side="r", lumbar_angle=0.0, knee_angle=0.0):
    """Segments of a gait10dof18musc-type OpenSim model (`jaxmbd.datasets.read_osim` result) with
    bodies pelvis, torso, femur_*, tibia_*, talus_*, calcn_*, toes_* and joints back, hip_*,
    knee_*, ankle_*, subtalar_*, mtp_*, the 7-body model's layout. The torso is welded to the
    pelvis at `lumbar_angle` rad; the knee centre is fixed at its CustomJoint translation at
    `knee_angle` rad (OpenSim's moves with flexion). **Raises:** ValueError naming what the model
    lacks (other models: `jaxmbd.biomech.SagittalModel` and `jaxmbd.biomech.legs`)."""
    b, j = osim.bodies, osim.joints
    missing = [n for n in ("pelvis", "torso", *(f"{x}_{side}" for x in ("femur", "tibia", "talus", "calcn", "toes"))) if n not in b]
    missing += [n for n in ("back", *(f"{x}_{side}" for x in ("hip", "knee", "ankle", "subtalar", "mtp"))) if n not in j]
    if missing:
        raise ValueError(f"{osim.source}: the 7-body gait model needs a gait10dof18musc-type model; this one lacks {', '.join(missing)}")
    xy = lambda v: np.asarray(v, float)[:2]
    back = j["back"]
    torso_com = xy(back.parent.translation) + rotate(lumbar_angle, xy(b["torso"].com) - xy(back.child.translation))
    m, izz, com = lump([(b["pelvis"].mass, b["pelvis"].izz, xy(b["pelvis"].com)), (b["torso"].mass, b["torso"].izz, torso_com)])
    hip = j[f"hip_{side}"]
    hat = Segment(m, izz, tuple(com), tuple(xy(hip.parent.translation)))
    femur, tibia = b[f"femur_{side}"], b[f"tibia_{side}"]
    knee = j[f"knee_{side}"]
    knee_point = xy(knee.parent.translation) + xy(knee.translation(knee_angle))
    thigh = Segment(femur.mass, femur.izz, tuple(xy(femur.com) - xy(hip.child.translation)), tuple(knee_point - xy(hip.child.translation)))
    ankle = j[f"ankle_{side}"]
    shank = Segment(tibia.mass, tibia.izz, tuple(xy(tibia.com) - xy(knee.child.translation)), tuple(xy(ankle.parent.translation) - xy(knee.child.translation)))
    sub, mtp = j[f"subtalar_{side}"], j[f"mtp_{side}"]
    talus, calcn, toes = b[f"talus_{side}"], b[f"calcn_{side}"], b[f"toes_{side}"]
    o_talus = -xy(ankle.child.translation)
    o_calcn = o_talus + xy(sub.parent.translation) - xy(sub.child.translation)
    o_toes = o_calcn + xy(mtp.parent.translation) - xy(mtp.child.translation)
    fm, fizz, fcom = lump(
        [(talus.mass, talus.izz, o_talus + xy(talus.com)), (calcn.mass, calcn.izz, o_calcn + xy(calcn.com)), (toes.mass, toes.izz, o_toes + xy(toes.com))]
    )
    foot = Segment(fm, fizz, tuple(fcom), tuple(o_toes))
    return Gait7Segments(hat, thigh, shank, foot)


def segments_winter(mass, thigh_length, shank_length, foot_length, hat_length=0.0, ankle_height=0.07):
    """Segments from Winter's anthropometric fractions (seed 003, table 1): thigh 0.100 of body
    mass, centre of mass 0.433 of its length from the proximal joint, radius of gyration 0.323;
    shank 0.0465 / 0.433 / 0.302; foot 0.0145 / 0.5 / 0.475 (centre of mass half way along the
    heel-toe line, `ankle_height` above it); HAT the rest (0.678), its centre of mass 0.626 of
    `hat_length` above the hip, radius of gyration 0.496. Segments hang along -y of their frames."""

    def seg(fm, fc, fr, length, distal):
        m = fm * mass
        return Segment(m, m * (fr * length) ** 2, (0.0, -fc * length), distal)

    thigh = seg(0.100, 0.433, 0.323, thigh_length, (0.0, -thigh_length))
    shank = seg(0.0465, 0.433, 0.302, shank_length, (0.0, -shank_length))
    fm = 0.0145 * mass
    foot = Segment(fm, fm * (0.475 * foot_length) ** 2, (0.25 * foot_length, -ankle_height), (0.75 * foot_length, -ankle_height))
    hm = mass - 2 * (thigh.mass + shank.mass + foot.mass)
    hl = max(hat_length, 1e-3)
    hat = Segment(hm, hm * (0.496 * hl) ** 2, (0.0, 0.626 * hl), (0.0, 0.0))
    return Gait7Segments(hat, thigh, shank, foot)


def pose(segments, coordinates):
    """Body coordinates q (7, 3) [x, y, phi] of the centres of mass for OpenSim coordinates
    (a mapping name -> value; angles rad, pelvis_tx/ty m; missing ones are 0)."""
    c = {k: float(coordinates.get(k, 0.0)) for k in COORDINATES}
    s = segments
    q = np.zeros((7, 3))
    origin = np.array([c["pelvis_tx"], c["pelvis_ty"]])
    phi = c["pelvis_tilt"]
    q[0] = [*(origin + rotate(phi, s.hat.com)), phi]
    hip = origin + rotate(phi, s.hat.distal)
    for k, side in enumerate(SIDES):
        a_thigh = phi + c[f"hip_flexion_{side}"]
        a_shank = a_thigh + c[f"knee_angle_{side}"]
        a_foot = a_shank + c[f"ankle_angle_{side}"]
        knee = hip + rotate(a_thigh, s.thigh.distal)
        ankle = knee + rotate(a_shank, s.shank.distal)
        q[1 + 3 * k] = [*(hip + rotate(a_thigh, s.thigh.com)), a_thigh]
        q[2 + 3 * k] = [*(knee + rotate(a_shank, s.shank.com)), a_shank]
        q[3 + 3 * k] = [*(ankle + rotate(a_foot, s.foot.com)), a_foot]
    return q


def gait7(segments, motion=None, loads=None, q0=None, gravity=(0.0, -9.80665), knee_distances=None, free=(),
          contacts=None):
    """Build the driven 7-body model.

    `motion`: mapping OpenSim coordinate name -> jaxmbd function of time (rad, m), or a number;
    missing coordinates are held at 0 (pelvis_ty at 1 m). `loads`: mapping side ("r"/"l") ->
    dict with any of fx, fy, px, py, tz (functions of time; the force in N at the global point
    (px, py), e.g. the measured centre of pressure, and a free moment tz N m) applied to that
    foot. `q0`: initial guess (7, 3); default the pose of the motion at t = 0.
    Driver names are the OpenSim coordinate names; joint names `hip_r`, `knee_r`, `ankle_r`, ...

    `knee_distances`: optional mapping side -> ((A, fA), (B, fB)) for a knee centre that moves in
    the thigh frame (OpenSim's CustomJoint knee): the revolute knee of that side is replaced by two
    distance drivers `knee_{side}_a`, `knee_{side}_b` from thigh points A, B (thigh segment frame,
    origin at the hip) to the shank frame origin, of lengths fA(t), fB(t). With both knees moving
    the model has 4 revolutes and 13
    drivers (still zero dof).

    `free`: pelvis coordinates ("pelvis_tx", "pelvis_ty", "pelvis_tilt") left undriven, one dof
    each, for forward simulation. `contacts`: mapping side -> list of keyword dicts of
    `ModelBuilder.ground_contact` (without `body`) added to that foot, e.g. heel and forefoot.
    """
    unknown = set(free) - {"pelvis_tx", "pelvis_ty", "pelvis_tilt"}
    if unknown:
        raise ValueError(f"gait7: free coordinates must be pelvis_tx, pelvis_ty or pelvis_tilt, not {sorted(unknown)}")
    s = segments
    motion = dict(motion or {})
    fns = {}
    for name in COORDINATES:
        f = motion.get(name, 1.0 if name == "pelvis_ty" else 0.0)
        fns[name] = Constant(f) if isinstance(f, (int, float)) else f
    if q0 is None:
        q0 = pose(s, {k: float(np.asarray(f(0.0)[0])) for k, f in fns.items()})
    q0 = np.asarray(q0, float)
    hat_c = np.asarray(s.hat.com)
    mb = ModelBuilder(gravity=gravity)
    mb.body("hat", s.hat.mass, s.hat.izz, q0[0])
    for k, side in enumerate(SIDES):
        mb.body(f"thigh_{side}", s.thigh.mass, s.thigh.izz, q0[1 + 3 * k])
        mb.body(f"shank_{side}", s.shank.mass, s.shank.izz, q0[2 + 3 * k])
        mb.body(f"foot_{side}", s.foot.mass, s.foot.izz, q0[3 + 3 * k])
    for side in SIDES:
        th, sh, ft = f"thigh_{side}", f"shank_{side}", f"foot_{side}"
        mb.revolute(("hat", th), (np.asarray(s.hat.distal) - hat_c, -np.asarray(s.thigh.com)), name=f"hip_{side}")
        if knee_distances and side in knee_distances:
            for tag, (point, fn) in zip("ab", knee_distances[side]):
                pts = (np.asarray(point, float) - np.asarray(s.thigh.com), -np.asarray(s.shank.com))
                mb.distance_driver((th, sh), pts, fn, name=f"knee_{side}_{tag}")
        else:
            mb.revolute((th, sh), (np.asarray(s.thigh.distal) - np.asarray(s.thigh.com), -np.asarray(s.shank.com)), name=f"knee_{side}")
        mb.revolute((sh, ft), (np.asarray(s.shank.distal) - np.asarray(s.shank.com), -np.asarray(s.foot.com)), name=f"ankle_{side}")
    for name, axis in (("pelvis_tx", "x"), ("pelvis_ty", "y")):
        if name not in free:
            mb.coordinate_driver("hat", axis, fns[name], point=-hat_c, name=name)
    if "pelvis_tilt" not in free:
        mb.angle_driver("hat", fns["pelvis_tilt"], name="pelvis_tilt")
    for side in SIDES:
        th, sh, ft = f"thigh_{side}", f"shank_{side}", f"foot_{side}"
        mb.relative_angle_driver((th, "hat"), fns[f"hip_flexion_{side}"], name=f"hip_flexion_{side}")
        mb.relative_angle_driver((sh, th), fns[f"knee_angle_{side}"], name=f"knee_angle_{side}")
        mb.relative_angle_driver((ft, sh), fns[f"ankle_angle_{side}"], name=f"ankle_angle_{side}")
    for side, load in (loads or {}).items():
        mb.applied_load(f"foot_{side}", point_frame="global", name=f"grf_{side}", **load)
    for side, elements in (contacts or {}).items():
        for element in elements:
            mb.ground_contact(f"foot_{side}", **element)
    return mb.build()
