"""Rigid (weld) joint: coincident points and a fixed relative angle (3 equations)."""

from typing import Any

import jax
import jax.numpy as jnp

from .._custom_types import FamilyBodies, RealScalarLike
from ._base import AbstractConstraint, ConstraintTerms
from .relative_angle import RelativeAngle
from .revolute import Revolute


class Rigid(AbstractConstraint):
    """Revolute equations (points_i, points_j (k, 2) m) plus phi_i - phi_j = angle (k,) rad."""

    points_i: jax.Array
    points_j: jax.Array
    angle: jax.Array
    family = "rigid"
    nequations = 3
    point_sides = ("i", "j")

    def terms(self, qi: FamilyBodies, qdi: FamilyBodies, qj: FamilyBodies, qdj: FamilyBodies, t: RealScalarLike) -> ConstraintTerms:
        ids: dict[str, Any] = dict(names=self.names, body_i=self.body_i, body_j=self.body_j)
        pin = Revolute(points_i=self.points_i, points_j=self.points_j, **ids).terms(qi, qdi, qj, qdj, t)
        rot = RelativeAngle(angle=self.angle, **ids).terms(qi, qdi, qj, qdj, t)
        return ConstraintTerms(*(jnp.concatenate([a, b], axis=1) for a, b in zip(pin, rot)))
