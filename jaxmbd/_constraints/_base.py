"""Common interface of constraint families.

A family holds k constraints of one type, each with `nequations` scalar equations between
body i and body j (body index 0 is the fixed ground; bodies are numbered from 1 in file order).
Body indices and names are static; geometry and driver parameters are differentiable leaves.
All k constraints are evaluated together on arrays with a leading axis k.
"""

from typing import ClassVar, NamedTuple

import equinox as eqx
import jax

from .._custom_types import Array, FamilyBodies, Float, RealScalarLike
from .._functions import AbstractFunction
from .._math import perp, rotate


class ConstraintTerms(NamedTuple):
    """Residual and derivatives of a family of k constraints with nc equations each.

    phi (k, nc); jac_i, jac_j (k, nc, 3): d phi / d q_i, d phi / d q_j; phi_t (k, nc):
    partial time derivative; gamma (k, nc): right-hand side of the acceleration equation,
    -(Phi_q qd)_q qd - 2 Phi_qt qd - Phi_tt.
    """

    phi: jax.Array
    jac_i: jax.Array
    jac_j: jax.Array
    phi_t: jax.Array
    gamma: jax.Array


class BodyPoint(NamedTuple):
    """A body-fixed point seen from the global frame (arrays with a leading axis k)."""

    position: jax.Array  # (k, 2) r + A s
    arm: jax.Array  # (k, 2) A s, from the centre of mass to the point
    velocity: jax.Array  # (k, 2) rd + B s phid


def body_point(q: jax.Array, qd: jax.Array, s: jax.Array) -> BodyPoint:
    """Global position, arm and velocity of body-fixed points s (k, 2) on bodies q, qd (k, 3)."""
    arm = rotate(q[:, 2], s)
    return BodyPoint(q[:, :2] + arm, arm, qd[:, :2] + perp(arm) * qd[:, 2:3])


def point_jacobian(arm):
    """d(r + A s)/dq for arms A s (k, 2): shape (k, 2, 3)."""
    k = arm.shape[0]
    eye = jax.numpy.broadcast_to(jax.numpy.eye(2), (k, 2, 2))
    return jax.numpy.concatenate([eye, perp(arm)[:, :, None]], axis=-1)


class AbstractConstraint(eqx.Module):
    """A batch of constraints of one family between bodies `body_i` and `body_j`."""

    names: tuple[str, ...] = eqx.field(static=True)
    body_i: tuple[int, ...] = eqx.field(static=True)
    body_j: tuple[int, ...] = eqx.field(static=True)
    family: ClassVar[str]
    nequations: ClassVar[int]
    #: The sides ("i", "j") whose body-fixed points the family holds as `points_i` / `points_j`
    #: (k, 2) m, in the frames of `body_i` / `body_j`: what moves with a body's centre of mass.
    point_sides: ClassVar[tuple[str, ...]] = ()

    def terms(self, qi: FamilyBodies, qdi: FamilyBodies, qj: FamilyBodies, qdj: FamilyBodies, t: RealScalarLike) -> ConstraintTerms:
        """Residual, Jacobian blocks, Phi_t and gamma for bodies qi, qj (k, 3) at time t (s)."""
        raise NotImplementedError

    def __len__(self):
        return len(self.names)

    def points(self) -> tuple[jax.Array, ...]:
        """The body-fixed points of the sides in `point_sides`, each (k, 2) m."""
        return tuple(getattr(self, f"points_{side}") for side in self.point_sides)


class AbstractDriver(AbstractConstraint):
    """A constraint that prescribes a coordinate with a function of time f(t)."""

    function: eqx.AbstractVar[AbstractFunction]

    def force_direction(self, qi: FamilyBodies, qj: FamilyBodies, t: RealScalarLike) -> Float[Array, "k nc"]:
        """d phi / d f, shape (k, nc): the driver's reaction is lambda . (d phi / d f)."""
        raise NotImplementedError
