"""Revolute joint: a point of body i coincides with a point of body j (2 equations)."""

import jax
import jax.numpy as jnp

from .._custom_types import FamilyBodies, RealScalarLike
from ._base import AbstractConstraint, ConstraintTerms, body_point, point_jacobian


class Revolute(AbstractConstraint):
    """Phi = (r_i + A_i s_i) - (r_j + A_j s_j); points_i, points_j (k, 2) m in body frames."""

    points_i: jax.Array
    points_j: jax.Array
    family = "revolute"
    nequations = 2
    point_sides = ("i", "j")

    def terms(self, qi: FamilyBodies, qdi: FamilyBodies, qj: FamilyBodies, qdj: FamilyBodies, t: RealScalarLike) -> ConstraintTerms:
        pi = body_point(qi, qdi, self.points_i)
        pj = body_point(qj, qdj, self.points_j)
        phi = pi.position - pj.position
        gamma = pi.arm * qdi[:, 2:3] ** 2 - pj.arm * qdj[:, 2:3] ** 2
        return ConstraintTerms(phi, point_jacobian(pi.arm), -point_jacobian(pj.arm), jnp.zeros_like(phi), gamma)
