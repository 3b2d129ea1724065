"""`ModelBuilder`: build a `Model` by body and joint names, with validation before tracing."""

from collections import OrderedDict
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import numpy.typing as npt

from . import _constraints as C
from ._contact import FRICTION_MODELS, NEEDS_APPROACH, NORMAL_LAWS, CircleContact, GroundContact
from ._errors import ModelError
from ._forces import AppliedLoad, GeneralizedForce, RotationalSpringDamper, SpringDamper
from ._functions import AbstractFunction, Constant, function_signature, stack_functions
from ._model import Model
from ._validate import check_inertia, check_length, check_mass, check_quantity


def _vector(value, shape, what):
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape:
        raise ModelError(f"{what}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ModelError(f"{what}: values must be finite, got {arr.tolist()}")
    return arr


#: Two body names ("ground" for the fixed frame): the first and second body of a joint or force.
Bodies = Sequence[str]
#: Two body-fixed points (x, y) m, one per body of the pair: ((x0, y0), (x1, y1)) or a (2, 2) array.
Points = Sequence[npt.ArrayLike] | npt.ArrayLike
#: A function of time (s), or a number for a constant.
Function = AbstractFunction | float


class ModelBuilder:
    """Collects bodies, joints, drivers and forces by name, then `build()`s a `Model`.

    Points are body-fixed, measured from the body's centre of mass in its own frame (m); for the
    ground they are global coordinates. Angles in rad. Every method returns the builder.

    **Raises:** `ModelError` naming the body, joint or field at fault (unknown or duplicate names,
    wrong shapes, non-finite values, non-positive masses or inertias).
    """

    def __init__(self, gravity: npt.ArrayLike = (0.0, -9.81), alpha: float = 5.0, beta: float = 5.0):
        self._gravity = _vector(gravity, (2,), "gravity")
        self._alpha, self._beta = float(alpha), float(beta)
        self._bodies = []  # (name, mass, inertia, q, qd)
        self._joints = []  # (family class, name, bi, bj, leaves, static)
        self._drivers = []
        self._forces = []
        self._names = set()

    # bodies ----------------------------------------------------------------------------------
    def body(self, name: str, mass: float, inertia: float, q: npt.ArrayLike, qd: npt.ArrayLike = (0.0, 0.0, 0.0)) -> "ModelBuilder":
        """Add a body: mass kg (> 0), inertia kg m^2 about the centre of mass (> 0), q = [x, y, phi]."""
        if not isinstance(name, str) or not name:
            raise ModelError(f"body name must be a non-empty string, got {name!r}")
        if name == "ground" or any(b[0] == name for b in self._bodies):
            raise ModelError(f"duplicate body name {name!r}")
        mass, inertia = check_mass(float(mass), f"body {name!r}"), check_inertia(float(inertia), f"body {name!r}")
        q = _vector(q, (3,), f"body {name!r}: q")
        qd = _vector(qd, (3,), f"body {name!r}: qd")
        self._bodies.append((name, mass, inertia, q, qd))
        return self

    def _index(self, body, where):
        if body == "ground":
            return 0
        for i, b in enumerate(self._bodies):
            if b[0] == body:
                return i + 1
        known = [b[0] for b in self._bodies]
        raise ModelError(f"{where}: unknown body {body!r}; bodies are {known} and 'ground'")

    def _pair(self, bodies, where):
        if len(bodies) != 2:
            raise ModelError(f"{where}: expected two bodies, got {list(bodies)}")
        bi, bj = (self._index(b, where) for b in bodies)
        if bi == bj:
            raise ModelError(f"{where}: a constraint needs two different bodies, got {list(bodies)}")
        return bi, bj

    def _name(self, name, kind):
        if name is None:
            name = f"{kind}{len(self._joints) + len(self._drivers) + len(self._forces) + 1}"
        if name in self._names:
            raise ModelError(f"duplicate constraint or force name {name!r}")
        self._names.add(name)
        return name

    def _points(self, points, where):
        return _vector(points, (2, 2), f"{where}: points")

    def _function(self, function, where):
        if isinstance(function, (int, float)):
            function = Constant(function)
        if not isinstance(function, AbstractFunction):
            raise ModelError(f"{where}: function must be a jaxmbd function, got {type(function).__name__}")
        return function

    def _add(self, target, cls, name, bi, bj, **fields):
        target.append((cls, name, bi, bj, fields))
        return self

    # joints ----------------------------------------------------------------------------------
    def revolute(self, bodies: Bodies, points: Points, name: str | None = None) -> "ModelBuilder":
        """Point points[0] of bodies[0] coincides with points[1] of bodies[1]."""
        name = self._name(name, "revolute")
        bi, bj = self._pair(bodies, f"joint {name!r}")
        p = self._points(points, f"joint {name!r}")
        return self._add(self._joints, C.Revolute, name, bi, bj, points_i=p[0], points_j=p[1])

    def translational(self, bodies: Bodies, points: Points, axis: npt.ArrayLike, angle: float | None = None, name: str | None = None) -> "ModelBuilder":
        """Point points[1] of bodies[1] slides on the line through points[0] of bodies[0] along
        `axis` (bodies[0]'s frame); phi_0 - phi_1 = angle (default: from the initial q)."""
        name = self._name(name, "translational")
        bi, bj = self._pair(bodies, f"joint {name!r}")
        p = self._points(points, f"joint {name!r}")
        axis = _vector(axis, (2,), f"joint {name!r}: axis")
        if np.linalg.norm(axis) == 0:
            raise ModelError(f"joint {name!r}: axis must be non-zero")
        angle = self._initial_relative_angle(bi, bj) if angle is None else float(angle)
        return self._add(self._joints, C.Translational, name, bi, bj, points_i=p[0], points_j=p[1], axis=axis, angle=angle)

    def rigid(self, bodies: Bodies, points: Points, angle: float | None = None, name: str | None = None) -> "ModelBuilder":
        """Weld: coincident points and phi_0 - phi_1 = angle (default: from the initial q)."""
        name = self._name(name, "rigid")
        bi, bj = self._pair(bodies, f"joint {name!r}")
        p = self._points(points, f"joint {name!r}")
        angle = self._initial_relative_angle(bi, bj) if angle is None else float(angle)
        return self._add(self._joints, C.Rigid, name, bi, bj, points_i=p[0], points_j=p[1], angle=angle)

    def relative_angle(self, bodies: Bodies, angle: float, name: str | None = None) -> "ModelBuilder":
        """phi_0 - phi_1 = angle (rad)."""
        name = self._name(name, "relative_angle")
        bi, bj = self._pair(bodies, f"joint {name!r}")
        return self._add(self._joints, C.RelativeAngle, name, bi, bj, angle=float(angle))

    def distance(self, bodies: Bodies, points: Points, length: float, name: str | None = None) -> "ModelBuilder":
        """|P_1 - P_0| = length (m, > 0)."""
        name = self._name(name, "distance")
        bi, bj = self._pair(bodies, f"joint {name!r}")
        p = self._points(points, f"joint {name!r}")
        length = check_length(float(length), f"joint {name!r}")
        return self._add(self._joints, C.Distance, name, bi, bj, points_i=p[0], points_j=p[1], length=float(length))

    def absolute(self, body: str, fix: Sequence[str] = ("x", "y", "phi"), values: Sequence[float] | None = None, name: str | None = None) -> "ModelBuilder":
        """Hold coordinates `fix` (subset of x, y, phi) of `body` at `values` (default: initial q)."""
        name = self._name(name, "absolute")
        bi = self._index(body, f"joint {name!r}")
        if bi == 0:
            raise ModelError(f"joint {name!r}: the ground is already fixed")
        fix = list(fix)
        bad = [c for c in fix if c not in C.absolute.COMPONENTS]
        if bad or not fix or len(set(fix)) != len(fix):
            raise ModelError(f"joint {name!r}: fix must be distinct entries of x, y, phi, got {fix}")
        comps = [C.absolute.COMPONENTS[c] for c in fix]
        if values is None:
            values = [self._bodies[bi - 1][3][c] for c in comps]
        checked = _vector(values, (len(fix),), f"joint {name!r}: values")
        for c, v in zip(comps, checked):
            self._joints.append((C.Absolute, name, bi, 0, {"value": v, "component": c}))
        return self

    def _initial_relative_angle(self, bi, bj):
        phi = lambda b: 0.0 if b == 0 else self._bodies[b - 1][3][2]
        return phi(bi) - phi(bj)

    # drivers ---------------------------------------------------------------------------------
    def angle_driver(self, body: str, function: Function, name: str | None = None) -> "ModelBuilder":
        """phi_body = f(t)."""
        name = self._name(name, "angle_driver")
        bi = self._index(body, f"driver {name!r}")
        return self._add(self._drivers, C.AngleDriver, name, bi, 0, function=self._function(function, f"driver {name!r}"))

    def relative_angle_driver(self, bodies: Bodies, function: Function, name: str | None = None) -> "ModelBuilder":
        """phi_0 - phi_1 = f(t)."""
        name = self._name(name, "relative_angle_driver")
        bi, bj = self._pair(bodies, f"driver {name!r}")
        return self._add(self._drivers, C.RelativeAngleDriver, name, bi, bj, function=self._function(function, f"driver {name!r}"))

    def coordinate_driver(self, body: str, axis: str, function: Function, point: npt.ArrayLike = (0.0, 0.0), name: str | None = None) -> "ModelBuilder":
        """Global x or y of a body point = f(t) (seed 001 eq. 16)."""
        name = self._name(name, "coordinate_driver")
        bi = self._index(body, f"driver {name!r}")
        if axis not in ("x", "y"):
            raise ModelError(f"driver {name!r}: axis must be 'x' or 'y', got {axis!r}")
        point = _vector(point, (2,), f"driver {name!r}: point")
        fn = self._function(function, f"driver {name!r}")
        return self._add(self._drivers, C.CoordinateDriver, name, bi, 0, points_i=point, function=fn, coordinate=("x", "y").index(axis))

    def relative_coordinate_driver(
        self, bodies: Bodies, axis: str, function: Function, points: Points = ((0.0, 0.0), (0.0, 0.0)), name: str | None = None
    ) -> "ModelBuilder":
        """x or y (`axis`) of point points[1] of bodies[1] in the frame of bodies[0], measured from
        point points[0] of bodies[0], = f(t): a joint centre moving along a path in its parent."""
        name = self._name(name, "relative_coordinate_driver")
        bi, bj = self._pair(bodies, f"driver {name!r}")
        if axis not in ("x", "y"):
            raise ModelError(f"driver {name!r}: axis must be 'x' or 'y', got {axis!r}")
        p = self._points(points, f"driver {name!r}")
        fn = self._function(function, f"driver {name!r}")
        return self._add(self._drivers, C.RelativeCoordinateDriver, name, bi, bj, points_i=p[0], points_j=p[1], function=fn,
                         coordinate=("x", "y").index(axis))  # fmt: skip

    def distance_driver(self, bodies: Bodies, points: Points, function: Function, name: str | None = None) -> "ModelBuilder":
        """|P_1 - P_0| = f(t) (a linear actuator)."""
        name = self._name(name, "distance_driver")
        bi, bj = self._pair(bodies, f"driver {name!r}")
        p = self._points(points, f"driver {name!r}")
        fn = self._function(function, f"driver {name!r}")
        return self._add(self._drivers, C.DistanceDriver, name, bi, bj, points_i=p[0], points_j=p[1], function=fn)

    def point_offset_driver(self, bodies: Bodies, points: Points, direction: npt.ArrayLike, function: Function, name: str | None = None) -> "ModelBuilder":
        """P_1 = r_0 + A_0 (points[0] + u f(t)), u = direction / |direction| in bodies[0]'s frame."""
        name = self._name(name, "point_offset_driver")
        bi, bj = self._pair(bodies, f"driver {name!r}")
        p = self._points(points, f"driver {name!r}")
        direction = _vector(direction, (2,), f"driver {name!r}: direction")
        if np.linalg.norm(direction) == 0:
            raise ModelError(f"driver {name!r}: direction must be non-zero")
        fn = self._function(function, f"driver {name!r}")
        return self._add(self._drivers, C.PointOffsetDriver, name, bi, bj, points_i=p[0], points_j=p[1], direction=direction, function=fn)

    # forces ----------------------------------------------------------------------------------
    def spring_damper(
        self, bodies: Bodies, points: Points, k: float = 0.0, c: float = 0.0, l0: float = 0.0, fa: float = 0.0, name: str | None = None
    ) -> "ModelBuilder":
        """Point-to-point spring-damper-actuator f = -k (l - l0) - c ldot + fa."""
        name = self._name(name, "spring_damper")
        bi, bj = self._pair(bodies, f"force {name!r}")
        p = self._points(points, f"force {name!r}")
        self._forces.append(SpringDamper(name, bi, bj, *map(jnp.asarray, (p[0], p[1], float(k), float(c), float(l0), float(fa)))))
        return self

    def rotational_spring_damper(
        self, bodies: Bodies, k: float = 0.0, c: float = 0.0, theta0: float = 0.0, torque: float = 0.0, name: str | None = None
    ) -> "ModelBuilder":
        """Torque -k (theta - theta0) - c thetadot + torque on bodies[0], theta = phi_0 - phi_1."""
        name = self._name(name, "rotational_spring_damper")
        bi, bj = self._pair(bodies, f"force {name!r}")
        self._forces.append(RotationalSpringDamper(name, bi, bj, *map(jnp.asarray, (float(k), float(c), float(theta0), float(torque)))))
        return self

    def applied_load(
        self, body: str, fx: Function | None = None, fy: Function | None = None, px: Function | None = None,
        py: Function | None = None, tz: Function | None = None, point_frame: str = "body", name: str | None = None,
    ) -> "ModelBuilder":
        """Force (fx, fy)(t) N at point (px, py)(t) m and torque tz(t) N m on `body`."""
        name = self._name(name, "load")
        bi = self._index(body, f"force {name!r}")
        if point_frame not in ("body", "global"):
            raise ModelError(f"force {name!r}: point_frame must be 'body' or 'global', got {point_frame!r}")
        fns = [None if f is None else self._function(f, f"force {name!r}") for f in (fx, fy, px, py, tz)]
        self._forces.append(AppliedLoad(name, bi, *fns, point_frame=point_frame))
        return self

    def generalized_force(self, fn: Callable[..., jax.Array], name: str | None = None) -> "ModelBuilder":
        """A user function fn(t, q, qd) -> (nbody, 3) generalized forces."""
        name = self._name(name, "generalized_force")
        self._forces.append(GeneralizedForce(name, fn))
        return self

    # contacts --------------------------------------------------------------------------------
    def _contact_parameters(self, where, stiffness, exponent, law, damping, mu, smoothing, friction, approach_velocity,
                            tangential_stiffness):  # fmt: skip
        """Validated leaves of a contact's force laws (see `jaxmbd._contact.normal_force`)."""
        if law not in NORMAL_LAWS:
            raise ModelError(f"{where}: unknown law {law!r}; choose one of {NORMAL_LAWS}")
        if friction not in FRICTION_MODELS:
            raise ModelError(f"{where}: unknown friction {friction!r}; choose one of {FRICTION_MODELS}")
        if damping is None:
            damping = _DEFAULT_DAMPING[law]
        values = dict(
            stiffness=stiffness, exponent=exponent, damping=damping, mu=mu, smoothing=smoothing,
            approach_velocity=approach_velocity, tangential_stiffness=tangential_stiffness,
        )
        values = {k: float(_vector(v, (), f"{where}: {k}")) for k, v in values.items()}
        check_quantity("contact_stiffness", values["stiffness"], where, "stiffness")
        check_quantity("tangential_stiffness", values["tangential_stiffness"], where)
        for key in ("exponent", "smoothing", "approach_velocity", "mu"):
            check_quantity(key, values[key], where)
        if law in NEEDS_APPROACH and not 0 < values["damping"] <= 1:
            raise ModelError(f"{where}: the coefficient of restitution (damping) must lie in (0, 1], got {values['damping']}")
        if law == "hunt-crossley":
            check_quantity("contact_damping", values["damping"], where, "damping chi")
        return {k: jnp.asarray(v) for k, v in values.items()}

    def _radius(self, radius, where):
        radius = check_quantity("radius", float(_vector(radius, (), f"{where}: radius")), where)
        return jnp.asarray(radius)

    def ground_contact(
        self, body: str, point: npt.ArrayLike, radius: float, stiffness: float, exponent: float = 1.5, law: str = "hunt-crossley",
        damping: float | None = None, mu: float = 0.0, smoothing: float = 0.01, friction: str = "tanh", ground_height: float = 0.0,
        ground_angle: float = 0.0, approach_velocity: float = 1.0, name: str | None = None, tangential_stiffness: float = 1e4,
    ) -> "ModelBuilder":
        """A circle of `radius` m at body-fixed `point` (2,) m of `body` against the ground line
        through (0, `ground_height`) m at `ground_angle` rad. Normal `law` with `stiffness` K
        (N/m^n), `exponent` n and `damping` (chi s/m for "hunt-crossley", the restitution e for
        LN and Flores; default 0.3 s/m, e = 0.8); friction `mu`, `smoothing` v_s m/s, `friction`
        "tanh", "viscous" or "bristle" (a Dahl bristle of stiffness `tangential_stiffness` k_t
        N/m, unstretched at t0; `smoothing` unused); `approach_velocity` m/s for a contact
        closed at t0."""
        name = self._name(name, "contact")
        where = f"contact {name!r}"
        bj = self._index(body, where)
        if bj == 0:
            raise ModelError(f"{where}: the ground cannot touch itself")
        leaves = self._contact_parameters(where, stiffness, exponent, law, damping, mu, smoothing, friction, approach_velocity,
                                          tangential_stiffness)  # fmt: skip
        self._forces.append(GroundContact(
            name, 0, bj, **leaves, law=law, friction=friction,
            point=jnp.asarray(_vector(point, (2,), f"{where}: point")), radius=self._radius(radius, where),
            ground_height=jnp.asarray(float(ground_height)), ground_angle=jnp.asarray(float(ground_angle)),
        ))
        return self

    def circle_contact(
        self, bodies: Bodies, points: Points, radii: npt.ArrayLike, stiffness: float, exponent: float = 1.5,
        law: str = "hunt-crossley", damping: float | None = None, mu: float = 0.0, smoothing: float = 0.01, friction: str = "tanh",
        approach_velocity: float = 1.0, name: str | None = None, tangential_stiffness: float = 1e4,
    ) -> "ModelBuilder":
        """Circle radii[0] m at points[0] of bodies[0] against circle radii[1] at points[1] of
        bodies[1] (both convex); force-law arguments as `ground_contact`."""
        name = self._name(name, "contact")
        where = f"contact {name!r}"
        bi, bj = self._pair(bodies, where)
        p = self._points(points, where)
        radii = _vector(radii, (2,), f"{where}: radii")
        leaves = self._contact_parameters(where, stiffness, exponent, law, damping, mu, smoothing, friction, approach_velocity,
                                          tangential_stiffness)  # fmt: skip
        self._forces.append(CircleContact(
            name, bi, bj, **leaves, law=law, friction=friction, point_i=jnp.asarray(p[0]), point_j=jnp.asarray(p[1]),
            radius_i=self._radius(radii[0], where), radius_j=self._radius(radii[1], where),
        ))
        return self

    # build -----------------------------------------------------------------------------------
    def build(self) -> Model:
        """The `Model`, with constraints of one family (and driver-function kind) batched."""
        if not self._bodies:
            raise ModelError("a model needs at least one body")
        b = self._bodies
        return Model(
            body_names=tuple(x[0] for x in b),
            mass=jnp.asarray([x[1] for x in b]),
            inertia=jnp.asarray([x[2] for x in b]),
            q0=jnp.asarray(np.stack([x[3] for x in b])),
            qd0=jnp.asarray(np.stack([x[4] for x in b])),
            gravity=jnp.asarray(self._gravity),
            joints=_group(self._joints),
            drivers=_group(self._drivers),
            forces=tuple(self._forces),
            alpha=jnp.asarray(self._alpha),
            beta=jnp.asarray(self._beta),
        )


_STATIC_FIELDS = {"component", "coordinate"}
# Default damping parameter per law: chi (s/m) for Hunt-Crossley, e (-) for LN and Flores.
_DEFAULT_DAMPING = {"hertz": 0.0, "hunt-crossley": 0.3, "lankarani-nikravesh": 0.8, "flores": 0.8}


def _group(entries):
    groups = OrderedDict()
    for cls, name, bi, bj, fields in entries:
        fn = fields.get("function")
        key = (cls, None if fn is None else function_signature(fn))
        groups.setdefault(key, []).append((name, bi, bj, fields))
    families = []
    for (cls, _), members in groups.items():
        kwargs: dict[str, Any] = dict(
            names=tuple(m[0] for m in members), body_i=tuple(m[1] for m in members), body_j=tuple(m[2] for m in members)
        )
        for field in members[0][3]:
            values = [m[3][field] for m in members]
            if field in _STATIC_FIELDS:
                kwargs[field] = tuple(int(v) for v in values)
            elif field == "function":
                kwargs[field] = stack_functions(values)
            else:
                kwargs[field] = jnp.asarray(np.stack([np.asarray(v, dtype=float) for v in values]))
        families.append(cls(**kwargs))
    return tuple(families)
