"""Parametric builders of standard mechanisms. Rods are uniform: J = m l^2 / 12."""

import math

from .._builder import ModelBuilder
from .._functions import Linear
from .._model import Model


def _rod_inertia(mass, length):
    return mass * length**2 / 12.0


def pendulum(length: float = 1.0, mass: float = 1.0, angle: float = 0.0, gravity: float = 9.81, alpha: float = 5.0, beta: float = 5.0) -> Model:
    """A uniform rod hinged at one end to the ground at the origin, at `angle` rad from +x."""
    c, s = math.cos(angle), math.sin(angle)
    return (
        ModelBuilder(gravity=(0.0, -gravity), alpha=alpha, beta=beta)
        .body("rod", mass, _rod_inertia(mass, length), (0.5 * length * c, 0.5 * length * s, angle))
        .revolute(("ground", "rod"), ((0.0, 0.0), (-0.5 * length, 0.0)), name="hinge")
        .build()
    )


def double_pendulum(
    l1: float = 1.0, m1: float = 1.0, l2: float = 0.7, m2: float = 0.5, theta1: float = 0.0, theta2: float = 0.0,
    gravity: float = 9.81, alpha: float = 5.0, beta: float = 5.0,
) -> Model:
    """Two uniform rods hinged end to end, the first to the ground at the origin; absolute angles
    theta1, theta2 rad from +x (0, 0: released horizontal)."""
    c1, s1, c2, s2 = math.cos(theta1), math.sin(theta1), math.cos(theta2), math.sin(theta2)
    return (
        ModelBuilder(gravity=(0.0, -gravity), alpha=alpha, beta=beta)
        .body("rod1", m1, _rod_inertia(m1, l1), (0.5 * l1 * c1, 0.5 * l1 * s1, theta1))
        .body("rod2", m2, _rod_inertia(m2, l2), (l1 * c1 + 0.5 * l2 * c2, l1 * s1 + 0.5 * l2 * s2, theta2))
        .revolute(("ground", "rod1"), ((0.0, 0.0), (-0.5 * l1, 0.0)), name="hinge1")
        .revolute(("rod1", "rod2"), ((0.5 * l1, 0.0), (-0.5 * l2, 0.0)), name="hinge2")
        .build()
    )


def spring_pendulum(
    length: float = 1.0, mass: float = 1.0, k: float = 50.0, c: float = 2.0, l0: float = 0.2,
    anchor: tuple[float, float] = (0.5, 0.5), angle: float = 0.0, gravity: float = 9.81,
) -> Model:
    """A pendulum whose tip is tied to a ground `anchor` by a spring-damper (k N/m, c N s/m, l0 m)."""
    cth, sth = math.cos(angle), math.sin(angle)
    return (
        ModelBuilder(gravity=(0.0, -gravity))
        .body("rod", mass, _rod_inertia(mass, length), (0.5 * length * cth, 0.5 * length * sth, angle))
        .revolute(("ground", "rod"), ((0.0, 0.0), (-0.5 * length, 0.0)), name="hinge")
        .spring_damper(("ground", "rod"), (anchor, (0.5 * length, 0.0)), k=k, c=c, l0=l0, name="spring")
        .build()
    )


def slider_crank(
    crank: float = 0.1, rod: float = 0.3, offset: float = 0.0, omega: float = 2 * math.pi, theta0: float = 0.3,
    masses: tuple[float, float, float] = (1.0, 1.0, 0.5),
) -> Model:
    """Crank (length `crank` m) about the origin driven at theta = theta0 + omega t, connecting
    rod (`rod` m), slider on the line y = offset along x. Driven: zero degrees of freedom."""
    mc, mr, ms = masses
    th = theta0
    ax, ay = crank * math.cos(th), crank * math.sin(th)
    sx = ax + math.sqrt(rod**2 - (ay - offset) ** 2)
    beta = math.atan2(offset - ay, sx - ax)
    return (
        ModelBuilder()
        .body("crank", mc, _rod_inertia(mc, crank), (0.5 * ax, 0.5 * ay, th))
        .body("rod", mr, _rod_inertia(mr, rod), (0.5 * (ax + sx), 0.5 * (ay + offset), beta))
        .body("slider", ms, 0.01 * ms, (sx, offset, 0.0))
        .revolute(("ground", "crank"), ((0.0, 0.0), (-0.5 * crank, 0.0)), name="crank-pivot")
        .revolute(("crank", "rod"), ((0.5 * crank, 0.0), (-0.5 * rod, 0.0)), name="crank-pin")
        .revolute(("rod", "slider"), ((0.5 * rod, 0.0), (0.0, 0.0)), name="wrist-pin")
        .translational(("ground", "slider"), ((0.0, offset), (0.0, 0.0)), axis=(1.0, 0.0), angle=0.0, name="slide")
        .angle_driver("crank", Linear(th, omega), name="motor")
        .build()
    )


def four_bar(
    ground: float = 0.4, crank: float = 0.1, coupler: float = 0.35, rocker: float = 0.3, omega: float = 2 * math.pi,
    theta0: float = 0.5, masses: tuple[float, float, float] = (1.0, 1.0, 1.0),
) -> Model:
    """Crank-rocker four-bar: ground pivots at (0, 0) and (`ground`, 0); crank driven at
    theta = theta0 + omega t; assembled in the open (elbow-up) branch."""
    a, b, c, d = crank, coupler, rocker, ground
    th = theta0
    ax, ay = a * math.cos(th), a * math.sin(th)
    # rocker tip B: |B - A| = b, |B - (d, 0)| = c, upper intersection
    ex, ey = d - ax, -ay
    e = math.hypot(ex, ey)
    along = (b**2 - c**2 + e**2) / (2 * e)
    h = math.sqrt(max(b**2 - along**2, 0.0))
    bx = ax + (along * ex - h * ey) / e
    by = ay + (along * ey + h * ex) / e
    if by < 0:
        bx, by = ax + (along * ex + h * ey) / e, ay + (along * ey - h * ex) / e
    phib = math.atan2(by - ay, bx - ax)
    phic = math.atan2(by, bx - d)
    m1, m2, m3 = masses
    return (
        ModelBuilder()
        .body("crank", m1, _rod_inertia(m1, a), (0.5 * ax, 0.5 * ay, th))
        .body("coupler", m2, _rod_inertia(m2, b), (0.5 * (ax + bx), 0.5 * (ay + by), phib))
        .body("rocker", m3, _rod_inertia(m3, c), (0.5 * (d + bx), 0.5 * by, phic))
        .revolute(("ground", "crank"), ((0.0, 0.0), (-0.5 * a, 0.0)), name="O2")
        .revolute(("crank", "coupler"), ((0.5 * a, 0.0), (-0.5 * b, 0.0)), name="A")
        .revolute(("coupler", "rocker"), ((0.5 * b, 0.0), (0.5 * c, 0.0)), name="B")
        .revolute(("ground", "rocker"), ((d, 0.0), (-0.5 * c, 0.0)), name="O4")
        .angle_driver("crank", Linear(th, omega), name="motor")
        .build()
    )


STANDARD = {
    "pendulum": pendulum,
    "double-pendulum": double_pendulum,
    "spring-pendulum": spring_pendulum,
    "slider-crank": slider_crank,
    "four-bar": four_bar,
}
