"""Force elements. Each returns generalized forces on the augmented body array.

A force element `e` provides `e.generalized(q, qd, t) -> (nbody + 1, 3)` (row 0 is the ground,
discarded), `e.potential(q) -> scalar` (J, zero for non-conservative elements) and
`e.power_nonconservative(q, qd, t) -> scalar` (W, the power of its non-conservative part).
`q`, `qd` here are the augmented arrays (nbody + 1, 3) whose row 0 is the ground at rest.
Gravity is not an element: it comes from `Model.gravity`.
"""

from typing import ClassVar
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp

from ._custom_types import Array, AugmentedBodyArray, Float, RealScalarLike
from ._functions import AbstractFunction
from ._math import cross, perp, rotate, safe_norm


def point_load(nrows, body, arm, force):
    """Generalized force (nrows, 3) of a force (2,) N applied at arm (2,) m from body's centre."""
    gen = jnp.concatenate([force, cross(arm, force)[None]])
    return jnp.zeros((nrows, 3)).at[body].add(gen)


class AbstractForce(eqx.Module):
    """A force element acting on one or two bodies."""

    name: str = eqx.field(static=True)
    #: The sides ("i", "j") whose body-fixed points the element holds as `points_i` / `points_j`
    #: (2,) m (see `AbstractConstraint.point_sides`).
    point_sides: ClassVar[tuple[str, ...]] = ()

    def generalized(self, q: AugmentedBodyArray, qd: AugmentedBodyArray, t: RealScalarLike) -> AugmentedBodyArray:
        raise NotImplementedError

    def potential(self, q: AugmentedBodyArray) -> Float[Array, ""]:
        return jnp.zeros(())

    def power_nonconservative(self, q: AugmentedBodyArray, qd: AugmentedBodyArray, t: RealScalarLike) -> Float[Array, ""]:
        return jnp.zeros(())


class SpringDamper(AbstractForce):
    """Point-to-point spring-damper-actuator (seed 001 eq. 17-20).

    f = -k (l - l0) - c ldot + fa along u = (P_j - P_i)/l, pushing the points apart when f > 0.
    k N/m, c N s/m, l0 m, fa N; points_i, points_j (2,) m in the body frames.
    """

    point_sides = ("i", "j")
    body_i: int = eqx.field(static=True)
    body_j: int = eqx.field(static=True)
    points_i: jax.Array
    points_j: jax.Array
    k: jax.Array
    c: jax.Array
    l0: jax.Array
    fa: jax.Array

    def _geometry(self, q, qd):
        ai = rotate(q[self.body_i, 2], self.points_i)
        aj = rotate(q[self.body_j, 2], self.points_j)
        d = q[self.body_j, :2] + aj - q[self.body_i, :2] - ai
        vd = qd[self.body_j, :2] + perp(aj) * qd[self.body_j, 2] - qd[self.body_i, :2] - perp(ai) * qd[self.body_i, 2]
        length = safe_norm(d)
        u = d / length
        return ai, aj, length, u, jnp.dot(u, vd)

    def generalized(self, q: AugmentedBodyArray, qd: AugmentedBodyArray, t: RealScalarLike) -> AugmentedBodyArray:
        ai, aj, length, u, ldot = self._geometry(q, qd)
        f = -self.k * (length - self.l0) - self.c * ldot + self.fa
        n = q.shape[0]
        return point_load(n, self.body_j, aj, f * u) + point_load(n, self.body_i, ai, -f * u)

    def potential(self, q: AugmentedBodyArray) -> Float[Array, ""]:
        _, _, length, _, _ = self._geometry(q, jnp.zeros_like(q))
        return 0.5 * self.k * (length - self.l0) ** 2

    def power_nonconservative(self, q: AugmentedBodyArray, qd: AugmentedBodyArray, t: RealScalarLike) -> Float[Array, ""]:
        _, _, _, _, ldot = self._geometry(q, qd)
        return (-self.c * ldot + self.fa) * ldot


class RotationalSpringDamper(AbstractForce):
    """Torque on body i: -k (theta - theta0) - c thetadot + torque, theta = phi_i - phi_j;
    the opposite torque acts on body j. k N m/rad, c N m s/rad, theta0 rad, torque N m."""

    body_i: int = eqx.field(static=True)
    body_j: int = eqx.field(static=True)
    k: jax.Array
    c: jax.Array
    theta0: jax.Array
    torque: jax.Array

    def angle(self, q: AugmentedBodyArray, qd: AugmentedBodyArray) -> tuple[Float[Array, ""], Float[Array, ""]]:
        """(theta rad, thetadot rad/s): phi_i - phi_j and its rate."""
        return q[self.body_i, 2] - q[self.body_j, 2], qd[self.body_i, 2] - qd[self.body_j, 2]

    def moment(self, q: AugmentedBodyArray, qd: AugmentedBodyArray) -> Float[Array, ""]:
        """The torque on body i (N m): -k (theta - theta0) - c thetadot + torque."""
        theta, thetadot = self.angle(q, qd)
        return -self.k * (theta - self.theta0) - self.c * thetadot + self.torque

    def generalized(self, q: AugmentedBodyArray, qd: AugmentedBodyArray, t: RealScalarLike) -> AugmentedBodyArray:
        tau = self.moment(q, qd)
        return jnp.zeros((q.shape[0], 3)).at[self.body_i, 2].add(tau).at[self.body_j, 2].add(-tau)

    def potential(self, q: AugmentedBodyArray) -> Float[Array, ""]:
        theta, _ = self.angle(q, q)
        return 0.5 * self.k * (theta - self.theta0) ** 2

    def power_nonconservative(self, q: AugmentedBodyArray, qd: AugmentedBodyArray, t: RealScalarLike) -> Float[Array, ""]:
        _, thetadot = self.angle(q, qd)
        return (-self.c * thetadot + self.torque) * thetadot


class AppliedLoad(AbstractForce):
    """A force (fx(t), fy(t)) N in the global frame and a torque tz(t) N m on one body, the force
    applied at a point (px(t), py(t)) m that may move; `point_frame` is "body" (the point is in
    the body frame, from the centre of mass) or "global" (e.g. a measured centre of pressure,
    seed 003 eq. 13). Any of the functions may be None (zero)."""

    body: int = eqx.field(static=True)
    fx: AbstractFunction | None
    fy: AbstractFunction | None
    px: AbstractFunction | None
    py: AbstractFunction | None
    tz: AbstractFunction | None
    point_frame: str = eqx.field(static=True, default="body")

    @staticmethod
    def _value(function, t):
        return jnp.zeros(()) if function is None else function(t)[0]

    def _arm_force(self, q, t):
        force = jnp.stack([self._value(self.fx, t), self._value(self.fy, t)])
        point = jnp.stack([self._value(self.px, t), self._value(self.py, t)])
        if self.point_frame == "global":
            arm = point - q[self.body, :2]
        else:
            arm = rotate(q[self.body, 2], point)
        return arm, force

    def generalized(self, q: AugmentedBodyArray, qd: AugmentedBodyArray, t: RealScalarLike) -> AugmentedBodyArray:
        arm, force = self._arm_force(q, t)
        return point_load(q.shape[0], self.body, arm, force).at[self.body, 2].add(self._value(self.tz, t))

    def power_nonconservative(self, q: AugmentedBodyArray, qd: AugmentedBodyArray, t: RealScalarLike) -> Float[Array, ""]:
        gen = self.generalized(q, qd, t)
        return jnp.sum(gen * qd)


class GeneralizedForce(AbstractForce):
    """A user function `fn(t, q, qd) -> (nbody, 3)` of generalized forces [Fx, Fy, torque about
    the centre of mass] (N, N m), with q, qd (nbody, 3) excluding the ground. Treated as
    non-conservative in energy balances. `fn` must be hashable (a plain function)."""

    fn: Callable = eqx.field(static=True)

    def generalized(self, q: AugmentedBodyArray, qd: AugmentedBodyArray, t: RealScalarLike) -> AugmentedBodyArray:
        gen = self.fn(t, q[1:], qd[1:])
        return jnp.concatenate([jnp.zeros((1, 3)), jnp.asarray(gen)])

    def power_nonconservative(self, q: AugmentedBodyArray, qd: AugmentedBodyArray, t: RealScalarLike) -> Float[Array, ""]:
        return jnp.sum(self.generalized(q, qd, t) * qd)
