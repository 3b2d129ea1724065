"""Translational (prismatic) joint: a point of body j moves on a line fixed in body i, and the
relative angle is fixed (2 equations)."""

import jax
import jax.numpy as jnp

from .._custom_types import FamilyBodies, RealScalarLike
from .._math import perp, rotate
from ._base import AbstractConstraint, ConstraintTerms, body_point
from .relative_angle import angle_jacobians


class Translational(AbstractConstraint):
    """n_i . (P_j - P_i) = 0 and phi_i - phi_j = angle.

    points_i (k, 2): a point of the line, body i frame (m); points_j (k, 2): the sliding point of
    body j (m); axis (k, 2): direction of the line in body i's frame (any length); angle (k,) rad.
    n_i = A_i perp(axis) / |axis|.
    """

    points_i: jax.Array
    points_j: jax.Array
    axis: jax.Array
    angle: jax.Array
    family = "translational"
    nequations = 2
    point_sides = ("i", "j")

    def terms(self, qi: FamilyBodies, qdi: FamilyBodies, qj: FamilyBodies, qdj: FamilyBodies, t: RealScalarLike) -> ConstraintTerms:
        pi = body_point(qi, qdi, self.points_i)
        pj = body_point(qj, qdj, self.points_j)
        normal_local = perp(self.axis) / jnp.linalg.norm(self.axis, axis=-1, keepdims=True)
        n = rotate(qi[:, 2], normal_local)
        d = pj.position - pi.position
        dd = pj.velocity - pi.velocity
        wi, wj = qdi[:, 2], qdj[:, 2]
        line = jnp.sum(n * d, -1)
        jac_line_i = jnp.concatenate([-n, (jnp.sum(perp(n) * d, -1) - jnp.sum(n * perp(pi.arm), -1))[:, None]], -1)
        jac_line_j = jnp.concatenate([n, jnp.sum(n * perp(pj.arm), -1)[:, None]], -1)
        # second time derivative of n . d with zero accelerations
        ndot = perp(n) * wi[:, None]
        ddd0 = -pj.arm * (wj**2)[:, None] + pi.arm * (wi**2)[:, None]
        line_tt = -line * wi**2 + 2 * jnp.sum(ndot * dd, -1) + jnp.sum(n * ddd0, -1)
        ang_i, ang_j = angle_jacobians(len(self))
        phi = jnp.stack([line, qi[:, 2] - qj[:, 2] - self.angle], -1)
        jac_i = jnp.concatenate([jac_line_i[:, None, :], ang_i], 1)
        jac_j = jnp.concatenate([jac_line_j[:, None, :], ang_j], 1)
        gamma = jnp.stack([-line_tt, jnp.zeros_like(line_tt)], -1)
        return ConstraintTerms(phi, jac_i, jac_j, jnp.zeros_like(phi), gamma)
