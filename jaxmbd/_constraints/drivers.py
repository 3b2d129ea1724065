"""Driving constraints: coordinates prescribed by functions of time f(t).

Each driver holds a stacked function (see `jaxmbd._functions`) returning (k,) values.
The reaction of a driver, reported by inverse dynamics, is lambda . d phi / d f: the torque
(N m) or force (N) that the driver applies along the coordinate it drives.
"""

import jax
import jax.numpy as jnp
import numpy as np

import equinox as eqx

from .._custom_types import Array, FamilyBodies, Float, RealScalarLike
from .._functions import AbstractFunction
from .._math import perp, rotate
from ._base import AbstractDriver, ConstraintTerms, body_point, point_jacobian
from .distance import distance_terms
from .relative_angle import angle_jacobians


def _minus_ones(k, n=1):
    return -jnp.ones((k, n))


class AngleDriver(AbstractDriver):
    """phi_i - f(t) = 0; body_j is the ground."""

    function: AbstractFunction
    family = "angle-driver"
    nequations = 1

    def terms(self, qi: FamilyBodies, qdi: FamilyBodies, qj: FamilyBodies, qdj: FamilyBodies, t: RealScalarLike) -> ConstraintTerms:
        f, fd, fdd = self.function(t)
        jac_i, _ = angle_jacobians(len(self))
        phi = (qi[:, 2] - f)[:, None]
        return ConstraintTerms(phi, jac_i, jnp.zeros_like(jac_i), -fd[:, None], fdd[:, None])

    def force_direction(self, qi: FamilyBodies, qj: FamilyBodies, t: RealScalarLike) -> Float[Array, "k nc"]:
        return _minus_ones(len(self))


class RelativeAngleDriver(AbstractDriver):
    """phi_i - phi_j - f(t) = 0."""

    function: AbstractFunction
    family = "relative-angle-driver"
    nequations = 1

    def terms(self, qi: FamilyBodies, qdi: FamilyBodies, qj: FamilyBodies, qdj: FamilyBodies, t: RealScalarLike) -> ConstraintTerms:
        f, fd, fdd = self.function(t)
        jac_i, jac_j = angle_jacobians(len(self))
        phi = (qi[:, 2] - qj[:, 2] - f)[:, None]
        return ConstraintTerms(phi, jac_i, jac_j, -fd[:, None], fdd[:, None])

    def force_direction(self, qi: FamilyBodies, qj: FamilyBodies, t: RealScalarLike) -> Float[Array, "k nc"]:
        return _minus_ones(len(self))


class CoordinateDriver(AbstractDriver):
    """(r_i + A_i s_i)[coordinate] - f(t) = 0, coordinate 0 (x) or 1 (y); points_i (k, 2) m."""

    points_i: jax.Array
    function: AbstractFunction
    coordinate: tuple[int, ...] = eqx.field(static=True)
    family = "coordinate-driver"
    nequations = 1
    point_sides = ("i",)

    def terms(self, qi: FamilyBodies, qdi: FamilyBodies, qj: FamilyBodies, qdj: FamilyBodies, t: RealScalarLike) -> ConstraintTerms:
        f, fd, fdd = self.function(t)
        p = body_point(qi, qdi, self.points_i)
        rows = np.arange(len(self))
        axis = np.asarray(self.coordinate)
        phi = (p.position[rows, axis] - f)[:, None]
        jac_i = point_jacobian(p.arm)[rows, axis][:, None, :]
        gamma = (p.arm[rows, axis] * qdi[:, 2] ** 2 + fdd)[:, None]
        return ConstraintTerms(phi, jac_i, jnp.zeros_like(jac_i), -fd[:, None], gamma)

    def force_direction(self, qi: FamilyBodies, qj: FamilyBodies, t: RealScalarLike) -> Float[Array, "k nc"]:
        return _minus_ones(len(self))


class RelativeCoordinateDriver(AbstractDriver):
    """e_a . A_i^T (P_j - P_i) - f(t) = 0: coordinate a (0: x, 1: y) of point P_j of body j in
    the frame of body i, measured from point P_i of body i (a prescribed path of a joint centre
    in the parent's frame; with body i the ground, a global coordinate). points_i, points_j
    (k, 2) m in their bodies' frames."""

    points_i: jax.Array
    points_j: jax.Array
    function: AbstractFunction
    coordinate: tuple[int, ...] = eqx.field(static=True)
    family = "relative-coordinate-driver"
    nequations = 1
    point_sides = ("i", "j")

    def _axis(self, qi):
        local = jnp.eye(2)[np.asarray(self.coordinate)]
        return rotate(qi[:, 2], local)

    def terms(self, qi: FamilyBodies, qdi: FamilyBodies, qj: FamilyBodies, qdj: FamilyBodies, t: RealScalarLike) -> ConstraintTerms:
        f, fd, fdd = self.function(t)
        pi = body_point(qi, qdi, self.points_i)
        pj = body_point(qj, qdj, self.points_j)
        g = self._axis(qi)  # the measuring axis in the global frame
        d, dd = pj.position - pi.position, pj.velocity - pi.velocity
        wi, wj = qdi[:, 2], qdj[:, 2]
        dot = lambda a, b: jnp.sum(a * b, axis=-1)
        phi = (dot(g, d) - f)[:, None]
        jac_j = jnp.concatenate([g, dot(g, perp(pj.arm))[:, None]], axis=-1)[:, None, :]
        jac_i = jnp.concatenate([-g, (dot(perp(g), d) - dot(g, perp(pi.arm)))[:, None]], axis=-1)[:, None, :]
        accel = -(wi**2) * dot(g, d) + 2 * wi * dot(perp(g), dd) + dot(g, pi.arm * wi[:, None] ** 2 - pj.arm * wj[:, None] ** 2)
        return ConstraintTerms(phi, jac_i, jac_j, -fd[:, None], (fdd - accel)[:, None])

    def force_direction(self, qi: FamilyBodies, qj: FamilyBodies, t: RealScalarLike) -> Float[Array, "k nc"]:
        return _minus_ones(len(self))


class DistanceDriver(AbstractDriver):
    """|P_j - P_i| - f(t) = 0 (a linear actuator between two pins); points (k, 2) m."""

    points_i: jax.Array
    points_j: jax.Array
    function: AbstractFunction
    family = "distance-driver"
    nequations = 1
    point_sides = ("i", "j")

    def terms(self, qi: FamilyBodies, qdi: FamilyBodies, qj: FamilyBodies, qdj: FamilyBodies, t: RealScalarLike) -> ConstraintTerms:
        f, fd, fdd = self.function(t)
        dist, jac_i, jac_j, dist_tt, _ = distance_terms(qi, qdi, qj, qdj, self.points_i, self.points_j)
        phi = (dist - f)[:, None]
        return ConstraintTerms(phi, jac_i, jac_j, -fd[:, None], (fdd - dist_tt)[:, None])

    def force_direction(self, qi: FamilyBodies, qj: FamilyBodies, t: RealScalarLike) -> Float[Array, "k nc"]:
        return _minus_ones(len(self))


class PointOffsetDriver(AbstractDriver):
    """P_j - (r_i + A_i (s_i + u f(t))) = 0 (seed 000 eq. 2): a point of body j follows a point of
    body i displaced by f(t) along the body-i-fixed direction u. points_i, points_j, direction
    (k, 2), direction normalised to unit length."""

    points_i: jax.Array
    points_j: jax.Array
    direction: jax.Array
    function: AbstractFunction
    family = "point-offset-driver"
    nequations = 2
    point_sides = ("i", "j")

    def _unit(self):
        return self.direction / jnp.linalg.norm(self.direction, axis=-1, keepdims=True)

    def terms(self, qi: FamilyBodies, qdi: FamilyBodies, qj: FamilyBodies, qdj: FamilyBodies, t: RealScalarLike) -> ConstraintTerms:
        f, fd, fdd = self.function(t)
        u_local = self._unit()
        offset = self.points_i + u_local * f[:, None]
        pi = body_point(qi, qdi, offset)
        pj = body_point(qj, qdj, self.points_j)
        u = rotate(qi[:, 2], u_local)
        wi, wj = qdi[:, 2:3], qdj[:, 2:3]
        phi = pj.position - pi.position
        phi_t = -u * fd[:, None]
        gamma = pj.arm * wj**2 - pi.arm * wi**2 + 2 * perp(u) * fd[:, None] * wi + u * fdd[:, None]
        return ConstraintTerms(phi, -point_jacobian(pi.arm), point_jacobian(pj.arm), phi_t, gamma)

    def force_direction(self, qi: FamilyBodies, qj: FamilyBodies, t: RealScalarLike) -> Float[Array, "k nc"]:
        return -rotate(qi[:, 2], self._unit())
