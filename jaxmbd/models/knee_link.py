"""Knee link model of seed 001 (Kasai et al. 2022, eq. 7-20, table 2): six links, link 1 fixed.

Links (table 2, m): L1 O-r1, L2 r1-r2, L3 r2-r4, L4 r3-d, L5 r3-r4, L6 r1-r3. Revolute joints
(eq. 7) R12 and R16 at r1, R23 at r2, R35 at r4, R54 and R64 at r3; L1 is held at
x1 = 0, y1 = L1, theta1 = pi/2 (eq. 8, so O = (0, L1/2) and r1 = (0, 3 L1/2)); the relative
angles theta1 - theta2 = phi12 and theta5 - theta4 = phi54 weld L2 to L1 and L5 to L4.
What moves is then a four-bar r1-r3-r4-r2: ground r1-r2 (L2), input link L6, coupler r3-r4
(L5, welded to L4) and rocker L3; with the table-2 lengths it is non-Grashof (a triple rocker),
so every input has dead points:

- absolute coupler angle theta4 = theta4_0 - omega t (eq. 9, bending): locks where L3 and L6
  are parallel (`dead_point("theta4")`);
- angle of L6 as input: locks where L3 and L5 are collinear, the paper's fig. 7 posture
  (`dead_point("theta6")`).

Each link is a body named "L1".."L6" whose x axis runs along the link, with the end points of
eq. 7 at +-l/2: L2 from r1 (-) to r2 (+), L3 from r4 (-) to r2 (+), L4 from d (-) to r3 (+),
L5 from r3 (-) to r4 (+), L6 from r3 (-) to r1 (+). The paper gives no masses: links are
uniform slender rods of linear density `density` (kg/m, J = m l^2 / 12).
"""

import math
from typing import Any

import numpy as np

from .._builder import ModelBuilder
from .._functions import AbstractFunction, Linear, Sine
from .._model import Model
from ..io import dump_model

LENGTHS = (0.082, 0.047, 0.037, 0.190, 0.014, 0.080)  # table 2: L1..L6, m
PHI12 = PHI54 = math.pi / 4  # relative angles of eq. 8, rad
THETA4_EXTENDED = math.pi / 2  # the extended knee the bending starts from (sec. 3.1), rad
#: The six link lengths L1..L6 (m).
Lengths = tuple[float, float, float, float, float, float]
EXTENDED_BRANCH = -1  # the assembly of the four-bar with the longer O-d span at theta4 = pi/2
DENSITY = 20.0  # kg/m of the links, not in the paper: L4 (the shank side) 3.8 kg, 9 kg in all
KINETIC = {"p_max": 0.8, "p_min": 0.4388, "period": 1000 * 0.0025}  # eq. 16 in sec. 3.2 (cm, cm, s)
CM = 0.01  # eq. 16's p_max, p_min read in cm (the links of table 2 are 8.2 .. 19 cm)


def _unit(angle):
    return np.array([math.cos(angle), math.sin(angle)])


def _angle(v):
    return math.atan2(v[1], v[0])


def _ground_points(lengths, phi12):
    l1, l2 = lengths[0], lengths[1]
    o, r1 = np.array([0.0, 0.5 * l1]), np.array([0.0, 1.5 * l1])
    return o, r1, r1 + l2 * _unit(math.pi / 2 - phi12)


def posture(
    theta4: float, lengths: Lengths = LENGTHS, branch: int = EXTENDED_BRANCH, phi12: float = PHI12, phi54: float = PHI54
) -> dict[str, Any] | None:
    """Closed-form posture at coupler angle theta4 (rad) on assembly `branch` (+1 or -1).

    Returns a dict of the joint points "O", "r1".."r4", "d" (2,) m and the link angles
    "theta1".."theta6" (rad), or None where theta4 cannot be assembled.
    """
    _, _, l3, l4, l5, l6 = lengths
    o, r1, r2 = _ground_points(lengths, phi12)
    psi = theta4 + phi54
    v = r2 - r1 - l5 * _unit(psi)  # = l6 (r3 - r1)/l6 + l3 (r2 - r4)/l3
    nv = float(np.linalg.norm(v))
    cos_a = (l6**2 + nv**2 - l3**2) / (2 * l6 * nv)
    if abs(cos_a) > 1:
        return None
    r3 = r1 + l6 * _unit(_angle(v) + branch * math.acos(cos_a))
    r4 = r3 + l5 * _unit(psi)
    points = {"O": o, "r1": r1, "r2": r2, "r3": r3, "r4": r4, "d": r3 - l4 * _unit(theta4)}
    angles = {
        "theta1": math.pi / 2, "theta2": math.pi / 2 - phi12, "theta3": _angle(r2 - r4),
        "theta4": theta4, "theta5": psi, "theta6": _angle(r1 - r3),
    }  # fmt: skip
    return points | angles


def _assembled(theta4, lengths, branch, phi12, phi54) -> dict[str, Any]:
    """`posture`, with a ValueError where theta4 (rad) cannot be assembled."""
    p = posture(theta4, lengths, branch, phi12, phi54)
    if p is None:
        raise ValueError(f"the linkage cannot be assembled at theta4 = {theta4!r} rad on branch {branch}")
    return p


def dead_point(
    input: str, start: float = THETA4_EXTENDED, direction: int = -1, lengths: Lengths = LENGTHS, branch: int = EXTENDED_BRANCH,
    phi12: float = PHI12, phi54: float = PHI54,
) -> float:
    """Input angle (rad) of the first dead point met when `input` moves from the posture at
    theta4 = `start` on `branch` in `direction` (+1 increasing, -1 decreasing).

    `input` "theta4" (absolute angle of L4, eq. 9): L3 parallel to L6, |r2 - r1 - l5 e(psi)| =
    |l6 -+ l3|; "theta6" (angle of L6): L3 and L5 collinear, |r2 - r3| = l3 +- l5. Both from the
    law of cosines in the four-bar r1-r3-r4-r2 (ground r1-r2 at gamma = pi/2 - phi12).
    """
    _, l2, l3, _, l5, l6 = lengths
    gamma = math.pi / 2 - phi12
    if input == "theta4":  # |l2 e(gamma) - l5 e(theta4 + phi54)| = diagonal
        x0, diagonals, a, b, shift = start, (l6 - l3, l6 + l3), l2, l5, gamma - phi54
    elif input == "theta6":  # r3 = r1 - l6 e(theta6): |l2 e(gamma) + l6 e(theta6)| = diagonal
        x0, diagonals, a, b, shift = _assembled(start, lengths, branch, phi12, phi54)["theta6"], (l3 + l5, l3 - l5), l2, l6, gamma + math.pi
    else:
        raise ValueError(f"input must be 'theta4' or 'theta6', got {input!r}")
    candidates = []
    for diag in diagonals:
        c = (a**2 + b**2 - diag**2) / (2 * a * b)
        if abs(c) <= 1:
            candidates += [shift + math.acos(c), shift - math.acos(c)]
    ahead = [((x - x0) * direction) % (2 * math.pi) for x in candidates]
    return x0 + direction * min(ahead)


def _builder(theta4_0, lengths, branch, density, phi12, phi54, gravity, alpha, beta):
    p = posture(theta4_0, lengths, branch, phi12, phi54)
    if p is None:
        raise ValueError(f"theta4_0 = {theta4_0} rad cannot be assembled with lengths {lengths}")
    ends = {  # (minus end, plus end) of each link
        "L1": ("O", "r1"), "L2": ("r1", "r2"), "L3": ("r4", "r2"), "L4": ("d", "r3"), "L5": ("r3", "r4"), "L6": ("r3", "r1"),
    }  # fmt: skip
    b = ModelBuilder(gravity=(0.0, -gravity), alpha=alpha, beta=beta)
    for i, (name, (minus, plus)) in enumerate(ends.items()):
        length, mass = lengths[i], density * lengths[i]
        centre = 0.5 * (p[minus] + p[plus])
        b.body(name, mass, mass * length**2 / 12, (*centre, p[f"theta{i + 1}"]))
    h = [0.5 * x for x in lengths]
    return (
        b.revolute(("L1", "L2"), ((h[0], 0.0), (-h[1], 0.0)), name="R12")
        .revolute(("L2", "L3"), ((h[1], 0.0), (h[2], 0.0)), name="R23")
        .revolute(("L3", "L5"), ((-h[2], 0.0), (h[4], 0.0)), name="R35")
        .revolute(("L5", "L4"), ((-h[4], 0.0), (h[3], 0.0)), name="R54")
        .revolute(("L1", "L6"), ((h[0], 0.0), (h[5], 0.0)), name="R16")
        .revolute(("L6", "L4"), ((-h[5], 0.0), (h[3], 0.0)), name="R64")
        .absolute("L1", values=(0.0, lengths[0], math.pi / 2), name="fix-L1")
        .relative_angle(("L1", "L2"), phi12, name="phi12")
        .relative_angle(("L5", "L4"), phi54, name="phi54")
    )


def knee_link(
    driver: str = "theta4", omega: float = 1.0, theta4_0: float | None = None, p_max: float = 3.0, p_min: float = 2.0,
    period: float = 2000 * 0.025,
    lengths: Lengths = LENGTHS, branch: int = EXTENDED_BRANCH, density: float = DENSITY, phi12: float = PHI12, phi54: float = PHI54,
    gravity: float = 9.81, alpha: float = 5.0, beta: float = 5.0,
) -> Model:  # fmt: skip
    """The driven (zero-dof) knee link model, assembled at coupler angle theta4_0 (rad).

    `driver`: "theta4" (eq. 9: theta4 = theta4_0 - omega t, bending at omega rad/s, a value
    the paper leaves out), "theta6" (angle of L6 = theta6_0 - omega t) or "d" (eq. 16: the
    height of point d, d_y = 0.5 (p_max - p_min) sin(2 pi t / period + 1) - p_min with p in
    cm and t = t_step dt in s, period = T_unit = 2000 dt = 50 s). theta4_0 defaults to the
    extended knee pi/2, for driver "d" to the posture with d at d_y(0) (`theta4_for_height`).
    """
    if theta4_0 is None:
        d0 = eq16_height(0.0, p_max, p_min, period)
        theta4_0 = THETA4_EXTENDED if driver != "d" else theta4_for_height(d0, lengths=lengths, branch=branch, phi12=phi12, phi54=phi54)
    b = _builder(theta4_0, lengths, branch, density, phi12, phi54, gravity, alpha, beta)
    if driver == "theta4":
        b.angle_driver("L4", Linear(theta4_0, -omega), name="theta4-driver")
    elif driver == "theta6":
        b.angle_driver("L6", Linear(_assembled(theta4_0, lengths, branch, phi12, phi54)["theta6"], -omega), name="theta6-driver")
    elif driver == "d":
        amplitude, offset = 0.5 * (p_max - p_min) * CM, -p_min * CM
        fn = Sine(amplitude=amplitude, omega=2 * math.pi / period, phase=1.0, offset=offset)
        b.coordinate_driver("L4", "y", fn, point=(-0.5 * lengths[3], 0.0), name="d-driver")
    else:
        raise ValueError(f"driver must be 'theta4', 'theta6' or 'd', got {driver!r}")
    return b.build()


def theta4_for_height(
    d_y: float, lo: float | None = None, hi: float | None = None, lengths: Lengths = LENGTHS, branch: int = EXTENDED_BRANCH,
    phi12: float = PHI12, phi54: float = PHI54,
) -> float:
    """Coupler angle theta4 (rad) in [lo, hi] (default 100-150 deg) where point d is at height
    d_y (m), by bisection of the closed-form posture (d_y rises monotonically with theta4 there
    on the default branch)."""
    lo, hi = math.radians(100.0) if lo is None else lo, math.radians(150.0) if hi is None else hi
    height = lambda th: _assembled(th, lengths, branch, phi12, phi54)["d"][1] - d_y
    if height(lo) * height(hi) > 0:
        raise ValueError(f"d_y = {d_y} m is not reached for theta4 in [{lo}, {hi}] rad")
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if height(lo) * height(mid) > 0 else (lo, mid)
    return 0.5 * (lo + hi)


def eq16_height(t: float, p_max: float, p_min: float, period: float) -> float:
    """d_y(t) of eq. 16 (m), p in cm, t and period in s."""
    return (0.5 * (p_max - p_min) * math.sin(2 * math.pi * t / period + 1.0) - p_min) * CM


def knee_link_kinetic(
    spring: bool = False, k: float = 1.0, c: float = 0.5, l0: float = 1.0, fa: float = -10.0, theta4_0: float | None = None,
    torque: AbstractFunction | None = None,
    lengths: Lengths = LENGTHS, branch: int = EXTENDED_BRANCH, density: float = DENSITY, phi12: float = PHI12, phi54: float = PHI54,
    gravity: float = 9.81, alpha: float = 5.0, beta: float = 5.0,
) -> Model:  # fmt: skip
    """The one-dof knee link under its weight, at rest at coupler angle theta4_0 (rad), by
    default where sec. 3.2's eq. 16 puts d at t = 0 (`KINETIC`: d_y(0) = -2.87 mm, theta4 =
    132.8 deg, the knee nearly straight: |r1 - d| = 243 of at most 270 mm).

    Without `spring` it falls (fig. 8). With `spring`, the spring-damper-actuator of eq. 17-20
    acts between d and r1: f = -k (l - l0) - c ldot + fa along d -> r1, positive pushing the
    points apart (k N/m, c N s/m, l0 m, fa N; the paper's values read in SI units).
    `torque`: a jaxmbd function of time, a torque on L4 (N m, counter-clockwise), e.g. the
    driver torque that inverse dynamics gives for a motion.
    """
    if theta4_0 is None:
        d0 = eq16_height(0.0, **KINETIC)
        theta4_0 = theta4_for_height(d0, lengths=lengths, branch=branch, phi12=phi12, phi54=phi54)
    b = _builder(theta4_0, lengths, branch, density, phi12, phi54, gravity, alpha, beta)
    if spring:
        points = ((-0.5 * lengths[3], 0.0), (0.5 * lengths[0], 0.0))
        b.spring_damper(("L4", "L1"), points, k=k, c=c, l0=l0, fa=fa, name="spring-damper")
    if torque is not None:
        b.applied_load("L4", tz=torque, name="torque-L4")
    return b.build()


def knee_link_spring(**parameters) -> Model:
    """`knee_link_kinetic(spring=True, **parameters)`: the shipped knee-link-spring model."""
    return knee_link_kinetic(spring=True, **parameters)


_ZOO = {
    "knee-link": (knee_link, "seed 001 knee link, theta4 = pi/2 - omega t (eq. 9) from the extended knee"),
    "knee-link-spring": (
        knee_link_spring,
        "seed 001 knee link under its weight with the spring-damper-actuator of eq. 17-20 between d and r1",
    ),
}


def zoo_files() -> dict[str, str]:
    """{name: TOML text} of the shipped knee-link model files (jaxmbd/models/<name>.toml)."""
    out = {}
    for name, (build, what) in _ZOO.items():
        header = (
            f"# {name}: {what}.\n# Generated by jaxmbd.models.knee_link.zoo_files() with default parameters; "
            "SI units, radians; see docs/model-format.md.\n"
        )
        out[name] = header + dump_model(build(), name=name)
    return out
