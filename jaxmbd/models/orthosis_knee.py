"""Seed 002 (Musalimov et al. 2018): a planar knee with cruciate four-bar, patella and quadriceps,
and the injured knee (cruciates removed) in a one-degree-of-freedom active orthosis.

Frame: the femur is the fixed base ("ground"); origin O at the centre of the femoral condyle
(radius `condyle_radius`), x anterior, y proximal along the femur; full extension has the tibia
hanging along -y with its plateau at y = -condyle_radius. Knee flexion theta (rad, positive
when the foot moves posteriorly) is phi_tibia = -pi/2 - theta. Every point below is given in
this frame at full extension (m); the builders convert them into body frames.

Sizes from section 4: femur 0.46 m, condyle radius 0.03 m, tibia 0.4 m and 3.75 kg, patella
with its ligament 0.31 kg, patella radius 0.023 m, thickness 0.75 radius (section 3). The paper
gives no attachment points, orthosis dimensions or masses: the defaults of `KneeGeometry` and
`OrthosisGeometry` are chosen values (cruciate lengths about 35 mm, crossing in the notch;
orthosis with a 40 mm lever crank and an 80 mm "patella" coupler), all parameters.
"""

import dataclasses
import math

import numpy as np
import numpy.typing as npt

from .._builder import ModelBuilder
from .._model import Model
from ..geometry import cross, perpendicular, rotate, rotation_matrix
from .._functions import AbstractFunction, Constant, Linear, Sine, Spline

Point = tuple[float, float]


@dataclasses.dataclass(frozen=True)
class KneeGeometry:
    """Healthy knee, femur frame at full extension (m, kg, kg m^2).

    ACL femur -> tibia and PCL femur -> tibia cross (fig. 4, links 6 and 7); the patella (disc
    with its ligament rod, link 4) is pinned to the tibial tuberosity and kept at `patella_track`
    from the trochlear centre (link 3: the disc gliding on the trochlea); the quadriceps (links
    1-2) runs from `quadriceps_origin` on the femoral shaft to the patella's upper pole.
    `tibia_inertia`, `patella_track`, `patella_inertia` None: uniform rod m L^2 / 12, condyle
    radius + thickness / 2, disc about a diameter m (r^2 / 4 + H^2 / 12).
    """

    femur_length: float = 0.46
    condyle_radius: float = 0.03
    tibia_length: float = 0.4
    tibia_mass: float = 3.75
    tibia_inertia: float | None = None
    acl_femur: Point = (-0.012, -0.005)
    acl_tibia: Point = (0.012, -0.035)
    pcl_femur: Point = (0.008, -0.010)
    pcl_tibia: Point = (-0.015, -0.040)
    tuberosity: Point = (0.03, -0.06)
    trochlea: Point = (0.0, 0.0)
    patella_radius: float = 0.023
    patella_thickness_ratio: float = 0.75
    patella_track: float | None = None
    patellar_ligament: float = 0.085
    patella_mass: float = 0.31
    patella_inertia: float | None = None
    quadriceps_origin: Point = (0.03, 0.30)

    @property
    def track(self) -> float:
        """Distance trochlear centre -> patella centre (m)."""
        h = self.patella_thickness_ratio * self.patella_radius
        return self.condyle_radius + 0.5 * h if self.patella_track is None else self.patella_track

    @property
    def tibia_top(self) -> np.ndarray:
        """Tibial plateau centre at extension (the tibia's proximal end), (2,)."""
        return np.array([0.0, -self.condyle_radius])

    @property
    def ankle(self) -> np.ndarray:
        """Distal end of the tibia at extension, (2,)."""
        return np.array([0.0, -self.condyle_radius - self.tibia_length])


@dataclasses.dataclass(frozen=True)
class OrthosisGeometry:
    """Orthosis of section 5.1, femur frame at full extension (m, kg).

    The upper shell is part of the femur. The lower shell, strapped (welded) to the tibia, turns
    about the `hinge` (flat "knee" joint 7); the "patella" lever (6) is pinned to the lower shell
    at `lever_pin` and to the ball-screw stock (4), which slides on the rail through `rail_point`
    along `rail_axis`; the screw runs from the motor at `motor` (distance along the rail from
    `rail_point`) to the stock, and its length is the driven coordinate.
    """

    hinge: Point = (0.0, 0.0)
    lever_pin: Point = (0.04, 0.0)
    lever_length: float = 0.08
    rail_point: Point = (0.05, 0.0)
    rail_axis: Point = (0.0, 1.0)
    motor: float = 0.25
    shell_mass: float = 0.5
    shell_com: Point = (0.0, -0.15)
    shell_length: float = 0.3
    stock_mass: float = 0.1
    stock_inertia: float = 1e-5
    lever_mass: float = 0.05


KNEE = KneeGeometry()
ORTHOSIS = OrthosisGeometry()


# closed-form geometry ----------------------------------------------------------------------
def _circles(c1, r1, c2, r2, side):
    """Intersection of circles (c1, r1), (c2, r2) left (side +1) or right (-1) of c1 -> c2."""
    e = c2 - c1
    d = math.hypot(*e)
    a = (r1**2 - r2**2 + d**2) / (2 * d)
    h = math.sqrt(r1**2 - a**2)
    return c1 + (a * e + side * h * np.array([-e[1], e[0]])) / d


def line_intersection(p1: npt.ArrayLike, p2: npt.ArrayLike, p3: npt.ArrayLike, p4: npt.ArrayLike) -> np.ndarray:
    """Intersection (..., 2) of the line p1-p2 with the line p3-p4 (points (..., 2))."""
    p1, p2, p3, p4 = map(np.asarray, (p1, p2, p3, p4))
    d1, d2 = p2 - p1, p4 - p3
    s = cross(p3 - p1, d2) / cross(d1, d2)
    return p1 + s[..., None] * d1


def _four_bar_side(g):
    """Branch (+1 or -1 for `_circles`) of the tibia's translation that is zero at extension."""
    c1 = np.asarray(g.acl_femur) - np.asarray(g.acl_tibia)
    e = (np.asarray(g.pcl_femur) - np.asarray(g.pcl_tibia)) - c1
    return 1.0 if cross(e, -c1) > 0 else -1.0


def healthy_pose(g: KneeGeometry, theta: float) -> dict[str, np.ndarray]:
    """Closed-form positions at flexion theta (rad): dict of the tibia's rotation `R` (2, 2) and
    translation `d` (2,) (a point p of the tibia at extension goes to R p + d), and the global
    points `acl_tibia`, `pcl_tibia`, `tuberosity`, `patella` (centre), `patella_top` (2,)."""
    rot = rotation_matrix(-theta)
    la = math.dist(g.acl_femur, g.acl_tibia)
    lp = math.dist(g.pcl_femur, g.pcl_tibia)
    c1 = np.asarray(g.acl_femur) - rot @ np.asarray(g.acl_tibia)
    c2 = np.asarray(g.pcl_femur) - rot @ np.asarray(g.pcl_tibia)
    d = _circles(c1, la, c2, lp, _four_bar_side(g))
    return _with_patella(g, rot, d)


def _with_patella(g, rot, d):
    tub = rot @ np.asarray(g.tuberosity) + d
    centre = _circles(np.asarray(g.trochlea), g.track, tub, g.patellar_ligament, 1.0)
    top = centre + g.patella_radius * (centre - tub) / g.patellar_ligament
    ligaments = {k: rot @ np.asarray(getattr(g, k)) + d for k in ("acl_tibia", "pcl_tibia")}
    return {"R": rot, "d": d, "tuberosity": tub, "patella": centre, "patella_top": top, **ligaments}


def instant_centre(g: KneeGeometry, theta: npt.ArrayLike) -> np.ndarray:
    """Instant centre L of the tibia relative to the femur at flexion theta (rad, scalar or (n,)):
    the crossing of the ACL and PCL lines, femur frame, (2,) or (n, 2) m."""
    theta = np.asarray(theta, float)
    poses = [healthy_pose(g, float(th)) for th in theta.reshape(-1)]
    acl_t = np.array([p["acl_tibia"] for p in poses])
    pcl_t = np.array([p["pcl_tibia"] for p in poses])
    ic = line_intersection(np.broadcast_to(g.acl_femur, acl_t.shape), acl_t, np.broadcast_to(g.pcl_femur, pcl_t.shape), pcl_t)
    return ic.reshape(theta.shape + (2,))


def velocity_instant_centre(q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """Instant centre of a body from its state q, qd (..., 3): r + perp(v) / omega, (..., 2)."""
    q, qd = np.asarray(q), np.asarray(qd)
    return q[..., :2] + np.stack([-qd[..., 1], qd[..., 0]], -1) / qd[..., 2:3]


def tibia_point(q_tibia: npt.ArrayLike, g: KneeGeometry, point: npt.ArrayLike | None = None) -> np.ndarray:
    """Global position (..., 2) of a tibia point given at extension (default: the ankle)."""
    point = g.ankle if point is None else np.asarray(point, float)
    q = np.asarray(q_tibia)
    local = rotation_matrix(math.pi / 2) @ (point - _tibia_q(g)[:2])  # extension frame has phi = -pi/2
    return q[..., :2] + rotate(q[..., 2], local)


def knee_flexion(q_tibia: npt.ArrayLike) -> np.ndarray:
    """Flexion theta (...,) rad from the tibia's coordinates (..., 3)."""
    return -np.pi / 2 - np.asarray(q_tibia)[..., 2]


def motion_deviation(
    q_healthy: npt.ArrayLike, q_orthosis: npt.ArrayLike, g: KneeGeometry, point: npt.ArrayLike | None = None
) -> tuple[float, np.ndarray]:
    """Deviation of the orthosis knee's motion from the healthy knee's along two motions of the
    tibia (n, 3) at the same flexions: the largest distance between the tibia point (default
    the ankle) in the two, divided by the largest excursion of that point in the healthy motion
    from its first sample. Returns (deviation, distances (n,) m)."""
    ph, po = tibia_point(q_healthy, g, point), tibia_point(q_orthosis, g, point)
    distance = np.linalg.norm(po - ph, axis=-1)
    return float(distance.max() / np.linalg.norm(ph - ph[0], axis=-1).max()), distance


def stock_travel(o: OrthosisGeometry, theta: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form slider-crank: the stock's position s along the rail from `rail_point` at
    flexion theta (rad, scalar or (n,)) and ds/dtheta (m/rad)."""
    theta = np.asarray(theta, float)
    h, k0, r0 = (np.asarray(v, float) for v in (o.hinge, o.lever_pin, o.rail_point))
    u = np.asarray(o.rail_axis, float) / math.hypot(*o.rail_axis)
    arm = rotate(-theta, k0 - h)  # hinge -> lever pin at theta
    k = h + arm
    dk = -perpendicular(arm)  # dK/dtheta
    w = r0 - k
    b = w @ u
    cc = np.sum(w * w, -1) - o.lever_length**2
    root = np.sqrt(b**2 - cc)
    db, dc = -dk @ u, -2 * np.sum(w * dk, -1)
    return -b + root, -db + (b * db - 0.5 * dc) / root


def screw_length(o: OrthosisGeometry, theta: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Ball-screw length motor -> stock (m) and its derivative d/dtheta (m/rad) at flexion theta."""
    s, ds = stock_travel(o, theta)
    return o.motor - s, -ds


# builders ----------------------------------------------------------------------------------
def _tibia_q(g, rot=None, d=None):
    """Tibia coordinates (3,) after the rigid motion p -> rot p + d (default: at extension)."""
    rot = np.eye(2) if rot is None else rot
    com = g.tibia_top + 0.5 * (g.ankle - g.tibia_top)
    p = rot @ com + (0.0 if d is None else d)
    return np.array([p[0], p[1], -math.pi / 2 + math.atan2(rot[1, 0], rot[0, 0])])


def _local(q, p):
    """Body-frame coordinates of the global point p for a body at q."""
    return rotation_matrix(-q[2]) @ (np.asarray(p, float) - q[:2])


def flexion_to_tibia_angle(function: AbstractFunction | float) -> AbstractFunction:
    """The jaxmbd function of phi_tibia = -pi/2 - theta(t) for a flexion function theta(t) of
    kind Constant, Linear, Sine or Spline (kept the same kind, so that the model has a file form)."""
    if isinstance(function, (int, float)):
        function = Constant(function)
    off = -math.pi / 2
    if isinstance(function, Constant):
        return Constant(off - function.value)
    if isinstance(function, Linear):
        return Linear(off - function.value, -function.rate)
    if isinstance(function, Sine):
        return Sine(-function.amplitude, function.omega, function.phase, off - function.offset)
    if isinstance(function, Spline):
        return Spline(function.t, off - function.values)
    raise TypeError(f"flexion function must be Constant, Linear, Sine or Spline, got {type(function).__name__}")


def default_flexion() -> Sine:
    """The healthy knee's default flexion theta(t) (rad): 0 -> 60 deg -> 0 in 1 s."""
    return Sine(amplitude=math.radians(30.0), omega=2 * math.pi, phase=-math.pi / 2, offset=math.radians(30.0))


def __getattr__(name):
    # DEFAULT_FLEXION (= default_flexion()) is made when asked for, not at import: a JAX array
    # made at import starts JAX's backends and fixes the dtype before the user configures JAX.
    if name == "DEFAULT_FLEXION":
        return default_flexion()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _patella(mb, g, pose, tibia_q):
    h = g.patella_thickness_ratio * g.patella_radius
    inertia = g.patella_mass * (g.patella_radius**2 / 4 + h**2 / 12) if g.patella_inertia is None else g.patella_inertia
    c, tub = pose["patella"], pose["tuberosity"]
    phi = math.atan2(*(tub - c)[::-1])
    mb.body("patella", g.patella_mass, inertia, (c[0], c[1], phi))
    mb.revolute(("tibia", "patella"), (_local(tibia_q, tub), (g.patellar_ligament, 0.0)), name="tuberosity")
    mb.distance(("ground", "patella"), (g.trochlea, (0.0, 0.0)), g.track, name="trochlea")
    return mb


def _tibia(mb, g, pose):
    q = _tibia_q(g, pose["R"], pose["d"])
    inertia = g.tibia_mass * g.tibia_length**2 / 12 if g.tibia_inertia is None else g.tibia_inertia
    mb.body("tibia", g.tibia_mass, inertia, q)
    return q


def healthy_knee_builder(
    g: KneeGeometry = KNEE, *, flexion: float = 0.0, knee_angle: AbstractFunction | float | None = None,
    quadriceps_length: AbstractFunction | None = None, gravity: float = 9.81, alpha: float = 5.0, beta: float = 5.0,
) -> ModelBuilder:
    """`ModelBuilder` of the healthy knee assembled at `flexion` (rad): bodies tibia, patella;
    joints `acl`, `pcl` (distances), `tuberosity` (revolute), `trochlea` (distance). Driven by
    either `quadriceps_length` (a jaxmbd function, m: distance driver `quadriceps`, whose
    reaction is minus the muscle tension) or `knee_angle` (flexion function theta(t), rad: angle
    driver `knee`; default `default_flexion()`, 0 -> 60 deg -> 0 in 1 s)."""
    if knee_angle is not None and quadriceps_length is not None:
        raise ValueError("give knee_angle or quadriceps_length, not both")
    pose = healthy_pose(g, flexion)
    mb = ModelBuilder(gravity=(0.0, -gravity), alpha=alpha, beta=beta)
    tq = _tibia(mb, g, pose)
    for name, f, t in (("acl", g.acl_femur, g.acl_tibia), ("pcl", g.pcl_femur, g.pcl_tibia)):
        mb.distance(("ground", "tibia"), (f, _local(_tibia_q(g), t)), math.dist(f, t), name=name)
    _patella(mb, g, pose, tq)
    if quadriceps_length is not None:
        mb.distance_driver(("ground", "patella"), (g.quadriceps_origin, (-g.patella_radius, 0.0)), quadriceps_length, name="quadriceps")
    else:
        mb.angle_driver("tibia", flexion_to_tibia_angle(default_flexion() if knee_angle is None else knee_angle), name="knee")
    return mb


def healthy_knee(g: KneeGeometry = KNEE, **kwargs) -> Model:
    """The healthy-knee `Model` (see `healthy_knee_builder`); zero degrees of freedom."""
    return healthy_knee_builder(g, **kwargs).build()


def quadriceps_length(g: KneeGeometry, theta: npt.ArrayLike) -> np.ndarray:
    """Closed-form quadriceps length (m) at flexion theta (rad, scalar or (n,))."""
    theta = np.asarray(theta, float)
    out = [math.dist(g.quadriceps_origin, healthy_pose(g, float(th))["patella_top"]) for th in theta.reshape(-1)]
    return np.asarray(out).reshape(theta.shape)


def default_screw(o: OrthosisGeometry = ORTHOSIS, flexion_max: float = math.pi / 3, period: float = 1.0) -> Sine:
    """Screw length from its extension value to that at `flexion_max` and back in `period` s."""
    l0, l1 = float(screw_length(o, 0.0)[0]), float(screw_length(o, flexion_max)[0])
    return Sine(amplitude=0.5 * (l0 - l1), omega=2 * math.pi / period, phase=math.pi / 2, offset=0.5 * (l0 + l1))


def orthosis_knee_builder(g: KneeGeometry = KNEE, o: OrthosisGeometry = ORTHOSIS, *, flexion: float = 0.0, screw: AbstractFunction | None = None, gravity: float = 9.81, alpha: float = 5.0, beta: float = 5.0) -> ModelBuilder:
    """`ModelBuilder` of the injured knee (no cruciates, no quadriceps actuator) in the orthosis,
    assembled at `flexion` (rad): bodies tibia, patella, shell, stock, lever; joints `strap`
    (tibia welded to the lower shell), `hinge`, `lever_shell`, `lever_stock`, `rail`,
    `tuberosity`, `trochlea`; distance driver `ball_screw` (screw length, m: default
    `default_screw`), whose reaction is the axial force pushing the stock away from the motor."""
    rot = rotation_matrix(-flexion)
    hinge = np.asarray(o.hinge, float)
    pose = _with_patella(g, rot, hinge - rot @ hinge)
    mb = ModelBuilder(gravity=(0.0, -gravity), alpha=alpha, beta=beta)
    tq = _tibia(mb, g, pose)
    _patella(mb, g, pose, tq)
    com = rot @ (np.asarray(o.shell_com) - hinge) + hinge
    sq = np.array([com[0], com[1], tq[2]])
    mb.body("shell", o.shell_mass, o.shell_mass * o.shell_length**2 / 12, sq)
    u = np.asarray(o.rail_axis, float) / math.hypot(*o.rail_axis)
    stock = np.asarray(o.rail_point) + float(stock_travel(o, flexion)[0]) * u
    pin = rot @ (np.asarray(o.lever_pin) - hinge) + hinge
    mid = 0.5 * (stock + pin)
    mb.body("stock", o.stock_mass, o.stock_inertia, (stock[0], stock[1], 0.0))
    mb.body("lever", o.lever_mass, o.lever_mass * o.lever_length**2 / 12, (mid[0], mid[1], math.atan2(*(stock - pin)[::-1])))
    half = 0.5 * o.lever_length
    mb.rigid(("tibia", "shell"), (_local(tq, com), (0.0, 0.0)), angle=0.0, name="strap")
    mb.revolute(("ground", "shell"), (hinge, _local(sq, hinge)), name="hinge")
    mb.revolute(("shell", "lever"), (_local(sq, pin), (-half, 0.0)), name="lever_shell")
    mb.revolute(("lever", "stock"), ((half, 0.0), (0.0, 0.0)), name="lever_stock")
    mb.translational(("ground", "stock"), (o.rail_point, (0.0, 0.0)), axis=u, angle=0.0, name="rail")
    motor = np.asarray(o.rail_point) + o.motor * u
    mb.distance_driver(("ground", "stock"), (motor, (0.0, 0.0)), default_screw(o) if screw is None else screw, name="ball_screw")
    return mb


def orthosis_knee(g: KneeGeometry = KNEE, o: OrthosisGeometry = ORTHOSIS, **kwargs) -> Model:
    """The orthosis-knee `Model` (see `orthosis_knee_builder`); zero degrees of freedom."""
    return orthosis_knee_builder(g, o, **kwargs).build()
