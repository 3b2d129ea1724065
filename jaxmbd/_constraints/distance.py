"""Distance constraint |P_j - P_i| = length (1 equation): a massless link with two pins."""

import jax
import jax.numpy as jnp

from .._custom_types import FamilyBodies, RealScalarLike
from .._math import perp, safe_norm
from ._base import AbstractConstraint, ConstraintTerms, body_point


def distance_terms(qi, qdi, qj, qdj, points_i, points_j):
    """|d| with d = P_j - P_i, its Jacobian blocks (k, 1, 3) and its second time derivative at
    zero accelerations, together with the unit vector u = d / |d| (k, 2)."""
    pi = body_point(qi, qdi, points_i)
    pj = body_point(qj, qdj, points_j)
    d = pj.position - pi.position
    dd = pj.velocity - pi.velocity
    length = safe_norm(d)
    u = d / length[:, None]
    jac_i = jnp.concatenate([-u, -jnp.sum(u * perp(pi.arm), -1, keepdims=True)], -1)[:, None, :]
    jac_j = jnp.concatenate([u, jnp.sum(u * perp(pj.arm), -1, keepdims=True)], -1)[:, None, :]
    ddd0 = -pj.arm * (qdj[:, 2:3] ** 2) + pi.arm * (qdi[:, 2:3] ** 2)
    udd = jnp.sum(u * dd, -1)
    length_tt = (jnp.sum(dd * dd, -1) - udd**2) / length + jnp.sum(u * ddd0, -1)
    return length, jac_i, jac_j, length_tt, u


class Distance(AbstractConstraint):
    """|P_j - P_i| - length = 0; points_i, points_j (k, 2) m; length (k,) m (> 0)."""

    points_i: jax.Array
    points_j: jax.Array
    length: jax.Array
    family = "distance"
    nequations = 1
    point_sides = ("i", "j")

    def terms(self, qi: FamilyBodies, qdi: FamilyBodies, qj: FamilyBodies, qdj: FamilyBodies, t: RealScalarLike) -> ConstraintTerms:
        dist, jac_i, jac_j, dist_tt, _ = distance_terms(qi, qdi, qj, qdj, self.points_i, self.points_j)
        phi = (dist - self.length)[:, None]
        return ConstraintTerms(phi, jac_i, jac_j, jnp.zeros_like(phi), -dist_tt[:, None])
