"""The passive knee: a linear spring-damper plus the double-exponential joint-limit moments of
Riener and Edrich (1999), with the rest angle shifted by the hip and ankle angles (the
bi-articular hamstrings and gastrocnemius).

Riener R, Edrich T (1999) Identification of passive elastic joint moments in the lower
extremities, J Biomech 32:539-544, eq. for the knee (degrees, N m, flexing moment positive; knee
flexion phi_K and hip flexion phi_H positive, ankle plantarflexion phi_A positive):

    M_K = exp(1.800 - 0.0352 phi_K + 0.0217 phi_H - 0.0460 phi_A)
        - exp(-3.971 + 0.0495 phi_K - 0.0128 phi_H - 0.0004 phi_A) - 4.820 + exp(2.220 - 0.150 phi_K)

Here, with theta the knee flexion (rad), the flexing moment on the knee is

    M = k1 exp(-k2 (theta - theta1)) - k3 exp(-k4 (theta2 - theta))
        - k (theta - theta0 - g_hip (phi_thigh - hip_ref) - g_ankle (ankle - ankle_ref)) - c thetadot + torque

- the extension limit k1 exp(-k2 (theta - theta1)) is R&E's exp(2.220 - 0.150 phi_K): k1 = e^2.220
  = 9.21 N m at theta1 = 0, k2 = 0.150 /deg = 8.59 /rad;
- the flexion limit k3 exp(-k4 (theta2 - theta)) is R&E's exp(-3.971 + 0.0495 phi_K) at hip and
  ankle 0: k4 = 0.0495 /deg = 2.84 /rad and, at theta2 = 120 deg, k3 = exp(-3.971 + 0.0495 * 120)
  = 7.16 N m;
- R&E's first term and constant are smooth over a swing's range: the linear spring k, theta0
  stands for them, and their hip and ankle terms move its rest angle by g_hip = 0.0217 / 0.0352 =
  0.62 rad per rad of hip flexion and g_ankle = 0.0460 / 0.0352 = 1.31 rad per rad of ankle
  dorsiflexion (R&E's phi_A is plantarflexion, hence the sign).

The hip angle is the thigh's angle in the global frame (phi_thigh; the pelvis tilt is not
measured in every trial and moves by a few degrees in walking), the ankle angle phi_foot -
phi_shank (dorsiflexion positive for a subject walking towards +x). Both enter relative to
`hip_ref`, `ankle_ref` (rad), so their sign conventions' offsets drop out.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

import jaxmbd

#: A scalar, possibly traced (rad, rad/s or N m).
Scalar = Float[Array, ""]
#: Augmented body rows (ground first) as force elements receive them.
Bodies = Float[Array, "nbody+1 3"]

#: Published values (Riener and Edrich 1999, converted to rad) and their units.
RIENER_EDRICH = {
    "k1": (float(np.exp(2.220)), "N m"),
    "k2": (0.150 * 180.0 / np.pi, "1/rad"),
    "theta1": (0.0, "rad"),
    "k3": (float(np.exp(-3.971 + 0.0495 * 120.0)), "N m"),
    "k4": (0.0495 * 180.0 / np.pi, "1/rad"),
    "theta2": (float(np.deg2rad(120.0)), "rad"),
    "g_hip": (0.0217 / 0.0352, "rad/rad"),
    "g_ankle": (0.0460 / 0.0352, "rad/rad"),
}


class PassiveKnee(jaxmbd.AbstractForce):
    """The flexing knee moment M of the module docstring, +M on the thigh and -M on the shank.

    `spring` is the linear part, a `RotationalSpringDamper` of bodies (thigh, shank) (theta =
    phi_thigh - phi_shank) whose rest angle theta0 the hip and ankle angles move; its k, c,
    theta0 and torque read as the knee's own (`k`, ...), so that parameter paths such as
    `forces.knee.k` are those of a linear knee. Body indices are augmented (ground 0); every
    constant is a differentiable leaf."""

    spring: jaxmbd.RotationalSpringDamper
    body_foot: int = eqx.field(static=True)
    k1: jax.Array
    k2: jax.Array
    theta1: jax.Array
    k3: jax.Array
    k4: jax.Array
    theta2: jax.Array
    g_hip: jax.Array
    g_ankle: jax.Array
    hip_ref: jax.Array
    ankle_ref: jax.Array

    @property
    def k(self) -> Scalar:
        """The linear spring's stiffness (N m/rad)."""
        return self.spring.k

    @property
    def c(self) -> Scalar:
        """The damping (N m s/rad)."""
        return self.spring.c

    @property
    def theta0(self) -> Scalar:
        """The rest angle at the reference hip and ankle angles (rad)."""
        return self.spring.theta0

    @property
    def torque(self) -> Scalar:
        """The constant flexing torque (N m)."""
        return self.spring.torque

    def angles(self, q: Bodies, qd: Bodies) -> tuple[Scalar, Scalar, Scalar, Scalar]:
        """(knee flexion rad, its rate rad/s, thigh angle rad, ankle angle rad)."""
        theta, rate = self.spring.angle(q, qd)
        thigh, shank = q[self.spring.body_i, 2], q[self.spring.body_j, 2]
        return theta, rate, thigh, q[self.body_foot, 2] - shank

    def rest_angle(self, thigh: Float[ArrayLike, ""], ankle: Float[ArrayLike, ""]) -> Scalar:
        """The linear spring's rest angle (rad) at the given thigh and ankle angles (rad)."""
        return self.theta0 + self.g_hip * (thigh - self.hip_ref) + self.g_ankle * (ankle - self.ankle_ref)

    def linear(self, q: Bodies) -> jaxmbd.RotationalSpringDamper:
        """`spring` with its rest angle where the thigh and ankle angles of q put it."""
        _, _, thigh, ankle = self.angles(q, q)
        return eqx.tree_at(lambda s: s.theta0, self.spring, self.rest_angle(thigh, ankle))

    def limits(self, theta: Float[ArrayLike, "..."]) -> Float[Array, "..."]:
        """The two exponential joint-limit moments (N m, flexing positive) at flexion theta rad."""
        return self.k1 * jnp.exp(-self.k2 * (theta - self.theta1)) - self.k3 * jnp.exp(-self.k4 * (self.theta2 - theta))

    def moment(self, q: Bodies, qd: Bodies) -> Scalar:
        """The flexing knee moment M (N m)."""
        theta, _ = self.spring.angle(q, qd)
        return self.limits(theta) + self.linear(q).moment(q, qd)

    def generalized(self, q: Bodies, qd: Bodies, t: float | Float[ArrayLike, ""]) -> Bodies:
        m = self.moment(q, qd)
        return jnp.zeros((q.shape[0], 3)).at[self.spring.body_i, 2].add(m).at[self.spring.body_j, 2].add(-m)

    def potential(self, q: Bodies) -> Scalar:
        """V (J) with -dV/dtheta the elastic part of M at the current rest angle; when the rest
        angle moves, `power_nonconservative` holds the rest of the elastic power."""
        theta, _ = self.spring.angle(q, q)
        return (self.linear(q).potential(q) + self.k1 / self.k2 * jnp.exp(-self.k2 * (theta - self.theta1))
                + self.k3 / self.k4 * jnp.exp(-self.k4 * (self.theta2 - theta)))  # fmt: skip

    def power_nonconservative(self, q: Bodies, qd: Bodies, t: float | Float[ArrayLike, ""]) -> Scalar:
        """Damper and torque power, and the work of the moving rest angle (W): the elastic
        moment's power is -dV/dt - k (theta - rest) d(rest)/dt."""
        theta, _, thigh, ankle = self.angles(q, qd)
        _, _, thigh_rate, ankle_rate = self.angles(qd, qd)
        rest_rate = self.g_hip * thigh_rate + self.g_ankle * ankle_rate
        return self.linear(q).power_nonconservative(q, qd, t) - self.k * (theta - self.rest_angle(thigh, ankle)) * rest_rate


def with_passive_knee(
    model: jaxmbd.Model,
    foot: str,
    *,
    name: str = "knee",
    exponential: bool = True,
    coupling: bool = True,
    hip_ref: float = 0.0,
    ankle_ref: float = 0.0,
) -> jaxmbd.Model:
    """`model` with its `RotationalSpringDamper` `name` replaced by a `PassiveKnee` of the same
    bodies, k, c, theta0 and torque, the foot body `foot`, and the published joint-limit terms
    (`exponential`, else k1 = k3 = 0) and rest-angle couplings (`coupling`, else 0).

    **Raises:** `ValueError` when `model` has no rotational spring-damper `name`."""
    names = [f.name for f in model.forces]
    old = model.forces[names.index(name)] if name in names else None
    if not isinstance(old, jaxmbd.RotationalSpringDamper):
        raise ValueError(f"the model has no rotational spring-damper {name!r} to make passive (forces: {names})")
    index = names.index(name)
    value = {key: RIENER_EDRICH[key][0] for key in RIENER_EDRICH}
    if not exponential:
        value["k1"] = value["k3"] = 0.0
    if not coupling:
        value["g_hip"] = value["g_ankle"] = 0.0
    a = lambda v: jnp.asarray(float(v))
    new = PassiveKnee(name, old, model.body_names.index(foot) + 1, **{key: a(value[key]) for key in RIENER_EDRICH},
                      hip_ref=a(hip_ref), ankle_ref=a(ankle_ref))  # fmt: skip
    return eqx.tree_at(lambda m: m.forces, model, model.forces[:index] + (new,) + model.forces[index + 1 :])
