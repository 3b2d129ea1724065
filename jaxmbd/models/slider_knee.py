"""Slider-driven prosthetic knee (seed 000, with the ball-screw / stock / "patella" arrangement of
seed 002 section 5.1): a parametric builder and the mechanism's two output coordinates.

Seed 000 only draws its 13-body mechanism, so this is a design of the same kind, dimensioned
here (every value a parameter; the defaults are this module's choice, not the paper's):

- **thigh** (the socket): a uniform rod from the hip (at the global origin) to the knee, held
  fixed at `thigh_angle`, or pivoted at the hip and driven by `thigh_motion`.
- **housing** (body 8 of eq. 2, length `housing_length` = l8): the ball-screw housing welded to
  the thigh, parallel to it, its axis `guide_offset` in front of the knee axis and its body x
  axis pointing from the hip towards the knee.
- **stock** (body 13 of eq. 2): the ball-screw nut and stock, sliding along the housing axis.
  With `driven`, eq. 2 places its centre at r_8 + A_8 [f(t), 0] with f(t) = -(l8/4) cos(omega t)
  (a two-equation point-offset driver) and a relative-angle constraint keeps it parallel to the
  housing: together they are the prismatic pair and its drive. Without `driven` it sits on a
  translational joint and is left free (one degree of freedom, for a user's actuator force).
- **patella**: the lever link pinned to the stock's knee-side end and to the shank.
- **shank** (pylon and foot as one uniform rod): hinged to the thigh at the knee; the patella
  pin sits `lever` from the knee centre. Pushing the stock towards the knee flexes the knee.

At t = 0 the stock is at the hip end of its stroke and the knee at `knee_angle0`; the stroke
l8/2 (default 40 mm) flexes it to 65.7 deg and back every 2 pi / omega = 6 s. Rods are
uniform, J = m l^2 / 12 (seed 000 gives J_i = 2 l_i / 3, which is not an inertia). Baumgarte
alpha = 0.8, beta = 35 and omega = pi/3 rad/s are the paper's table 1.
"""

import math

import numpy as np
import numpy.typing as npt

from ..geometry import rotate

from .._builder import ModelBuilder
from .._errors import ModelError
from .._functions import AbstractFunction, Sine
from .._model import Model

BODIES = ("thigh", "housing", "stock", "patella", "shank")
THIGH, HOUSING, STOCK, PATELLA, SHANK = range(len(BODIES))


def _rod_inertia(mass, length):
    return mass * length**2 / 12.0


def stroke_function(housing_length: float, omega: float) -> Sine:
    """Eq. 2's offset f(t) = -(l8/4) cos(omega t) (m) as a `Sine`, along the housing's x axis."""
    return Sine(amplitude=-housing_length / 4.0, omega=omega, phase=math.pi / 2.0)


def slider_knee_builder(
    thigh_length: float = 0.40,
    thigh_mass: float = 1.5,
    shank_length: float = 0.45,
    shank_mass: float = 1.5,
    housing_length: float = 0.08,
    housing_mass: float = 0.5,
    stock_length: float = 0.06,
    stock_mass: float = 0.15,
    link_length: float = 0.08,
    link_mass: float = 0.05,
    guide_offset: float = 0.04,
    lever: tuple[float, float] = (0.0, 0.04),
    knee_angle0: float = 0.0,
    omega: float = math.pi / 3.0,
    thigh_angle: float = -math.pi / 2.0,
    thigh_motion: AbstractFunction | None = None,
    driven: bool = True,
    gravity: float = 9.81,
    alpha: float = 0.8,
    beta: float = 35.0,
) -> ModelBuilder:
    """The `ModelBuilder` of `slider_knee` (add actuators or loads before `build()`).

    Lengths m, masses kg, angles rad, omega rad/s, gravity m/s^2 (along -y). `guide_offset`: the
    housing axis's distance in front of the knee axis. `lever` = (down, forward): the patella pin
    on the shank, measured from the knee centre along the shank and forwards. `knee_angle0`:
    knee flexion at t = 0, where the stock is at the hip end of its stroke. `thigh_angle`: the
    angle of hip -> knee (-pi/2: hanging vertically); `thigh_motion`: None (thigh fixed) or a
    jaxmbd function of t giving that angle about a hip pivot at the origin. `driven`: eq. 2
    drives the stock (zero degrees of freedom, with a fixed or driven thigh); False leaves it
    free on a translational joint named "guide". Names: joints "socket" (or "hip" and driver
    "hip-motion"), "mount", "guide", "stock-pin", "lever-pin", "knee"; driver "drive" (eq. 2).

    **Raises:** `ModelError` when the patella link cannot reach the shank pin at t = 0.
    """
    if thigh_motion is not None:
        if not isinstance(thigh_motion, AbstractFunction):
            raise ModelError(f"thigh_motion must be a jaxmbd function of time, got {type(thigh_motion).__name__}")
        thigh_angle = float(thigh_motion(0.0)[0])
    d = rotate(thigh_angle, (1.0, 0.0))  # hip -> knee
    forward = rotate(thigh_angle, (0.0, 1.0))  # in front of the knee when the thigh hangs
    knee = thigh_length * d

    def point(x_forward, y_up):
        """Global point from coordinates forwards of and above the knee centre, thigh frame."""
        return knee + x_forward * forward - y_up * d

    # t = 0: shank at flexion knee_angle0, patella pin C, stock pin B above it on the guide line.
    shank_angle = thigh_angle - knee_angle0
    down, ahead = lever
    c = rotate(-knee_angle0, (ahead, -down))  # C forwards / above the knee
    reach = link_length**2 - (guide_offset - c[0]) ** 2
    if reach <= 0:
        raise ModelError(
            f"slider_knee: the patella link ({link_length} m) cannot reach the shank pin from the guide line at "
            f"knee angle {knee_angle0} rad; lengthen link_length or move guide_offset towards the lever"
        )
    b_up = c[1] + math.sqrt(reach)
    stock_up = b_up + stock_length / 2.0
    housing_up = stock_up - housing_length / 4.0  # f(0) = -l8/4: the stock is l8/4 hip-wards
    pin_b, pin_c = point(guide_offset, b_up), point(*c)
    link_angle = math.atan2(*(pin_c - pin_b)[::-1])

    builder = ModelBuilder(gravity=(0.0, -gravity), alpha=alpha, beta=beta)
    shank_centre = knee + 0.5 * shank_length * rotate(shank_angle, (1.0, 0.0))
    rods = (  # name, mass, length, q at t = 0
        ("thigh", thigh_mass, thigh_length, (*(0.5 * knee), thigh_angle)),
        ("housing", housing_mass, housing_length, (*point(guide_offset, housing_up), thigh_angle)),
        ("stock", stock_mass, stock_length, (*point(guide_offset, stock_up), thigh_angle)),
        ("patella", link_mass, link_length, (*(0.5 * (pin_b + pin_c)), link_angle)),
        ("shank", shank_mass, shank_length, (*shank_centre, shank_angle)),
    )
    for name, mass, length, q in rods:
        builder.body(name, mass, _rod_inertia(mass, length), q)

    half_t, half_s = thigh_length / 2.0, shank_length / 2.0
    if thigh_motion is None:
        builder.absolute("thigh", name="socket")
    else:
        builder.revolute(("ground", "thigh"), ((0.0, 0.0), (-half_t, 0.0)), name="hip")
    mount = (half_t - housing_up, guide_offset)  # housing centre in the thigh frame
    builder.rigid(("thigh", "housing"), (mount, (0.0, 0.0)), angle=0.0, name="mount")
    if driven:
        builder.relative_angle(("housing", "stock"), 0.0, name="guide")
    else:
        builder.translational(("housing", "stock"), ((0.0, 0.0), (0.0, 0.0)), axis=(1.0, 0.0), angle=0.0, name="guide")
    builder.revolute(("stock", "patella"), ((stock_length / 2.0, 0.0), (-link_length / 2.0, 0.0)), name="stock-pin")
    builder.revolute(("patella", "shank"), ((link_length / 2.0, 0.0), (-half_s + down, ahead)), name="lever-pin")
    builder.revolute(("thigh", "shank"), ((half_t, 0.0), (-half_s, 0.0)), name="knee")
    if thigh_motion is not None:
        builder.angle_driver("thigh", thigh_motion, name="hip-motion")
    if driven:
        stroke = stroke_function(housing_length, omega)
        builder.point_offset_driver(("housing", "stock"), ((0.0, 0.0), (0.0, 0.0)), (1.0, 0.0), stroke, name="drive")
    return builder


def slider_knee(**parameters) -> Model:
    """The slider-driven knee `Model` (see the module docstring; parameters of
    `slider_knee_builder`). Default: thigh fixed, eq. 2 drive, zero degrees of freedom."""
    return slider_knee_builder(**parameters).build()


def knee_angle(q: npt.ArrayLike) -> np.ndarray:
    """Knee flexion phi_thigh - phi_shank (rad) of states q (..., 5, 3) of this model."""
    q = np.asarray(q)
    return q[..., THIGH, 2] - q[..., SHANK, 2]


def slider_displacement(q: npt.ArrayLike) -> np.ndarray:
    """Offset of the stock's centre from the housing's along the housing x axis (m), f(t) of
    eq. 2, for states q (..., 5, 3) of this model."""
    q = np.asarray(q)
    rel = q[..., STOCK, :2] - q[..., HOUSING, :2]
    phi = q[..., HOUSING, 2]
    return rel[..., 0] * np.cos(phi) + rel[..., 1] * np.sin(phi)
