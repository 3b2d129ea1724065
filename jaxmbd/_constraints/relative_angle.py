"""Relative angle constraint phi_i - phi_j - angle = 0 (1 equation)."""

import jax
import jax.numpy as jnp

from .._custom_types import FamilyBodies, RealScalarLike
from ._base import AbstractConstraint, ConstraintTerms


def angle_jacobians(k):
    """Jacobian blocks (k, 1, 3) of phi_i - phi_j."""
    e = jnp.broadcast_to(jnp.array([[0.0, 0.0, 1.0]]), (k, 1, 3))
    return e, -e


class RelativeAngle(AbstractConstraint):
    """phi_i - phi_j = angle (k,) rad."""

    angle: jax.Array
    family = "relative-angle"
    nequations = 1

    def terms(self, qi: FamilyBodies, qdi: FamilyBodies, qj: FamilyBodies, qdj: FamilyBodies, t: RealScalarLike) -> ConstraintTerms:
        phi = (qi[:, 2] - qj[:, 2] - self.angle)[:, None]
        jac_i, jac_j = angle_jacobians(len(self))
        zero = jnp.zeros_like(phi)
        return ConstraintTerms(phi, jac_i, jac_j, zero, zero)
