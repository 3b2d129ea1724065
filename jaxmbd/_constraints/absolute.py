"""Absolute constraints: one coordinate x, y or phi of a body held at a value (1 equation each)."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._custom_types import FamilyBodies, RealScalarLike
from ._base import AbstractConstraint, ConstraintTerms

COMPONENTS = {"x": 0, "y": 1, "phi": 2}


class Absolute(AbstractConstraint):
    """q_i[component] = value (k,) (m or rad); body_j is the ground. A joint that fixes several
    coordinates of a body appears as several entries with the same name."""

    value: jax.Array
    component: tuple[int, ...] = eqx.field(static=True)
    family = "absolute"
    nequations = 1

    def terms(self, qi: FamilyBodies, qdi: FamilyBodies, qj: FamilyBodies, qdj: FamilyBodies, t: RealScalarLike) -> ConstraintTerms:
        comp = np.asarray(self.component)
        onehot = jnp.asarray(np.eye(3)[comp])[:, None, :]
        phi = (qi[np.arange(len(comp)), comp] - self.value)[:, None]
        zero = jnp.zeros_like(phi)
        return ConstraintTerms(phi, onehot, jnp.zeros_like(onehot), zero, zero)
