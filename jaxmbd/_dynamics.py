"""Forward dynamics: accelerations and multipliers from the augmented equations of motion.

[M Phi_q^T; Phi_q 0][qdd; lambda] = [Q; gamma_B], gamma_B = gamma - 2 alpha (Phi_q qd + Phi_t)
- beta^2 Phi. M is diagonal, so lambda solves the Schur complement
(Phi_q M^-1 Phi_q^T) lambda = Phi_q M^-1 Q - gamma_B and qdd = M^-1 (Q - Phi_q^T lambda).
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from ._linalg import solve_spd_rows
from ._model import Model
from ._system import ConstraintSystem, augment, constraint_system, generalized_forces, gravity_forces


class Accelerations(NamedTuple):
    """qdd (nbody, 3); lam (m,); pivot: smallest pivot ratio of the Schur complement's elimination
    (near 0 when constraints are dependent, see `solve_spd_rows`) and pivot_row, the row where it
    occurs; power: power of non-conservative forces, constraint forces included (W); system: the
    constraint rows."""

    qdd: jax.Array
    lam: jax.Array
    pivot: jax.Array
    power: jax.Array
    system: ConstraintSystem
    pivot_row: jax.Array


class MassTerms(NamedTuple):
    """Constant parts of the equations of motion: inv_mass (3 nbody,) the diagonal of M^-1;
    weight (nbody, 3) the gravity forces."""

    inv_mass: jax.Array
    weight: jax.Array


def mass_terms(model: Model) -> MassTerms:
    """`MassTerms` of a model, to compute once outside a time loop."""
    return MassTerms(1.0 / model.mass_diagonal(), gravity_forces(model))


def accelerations(model: Model, q: jax.Array, qd: jax.Array, t: ArrayLike, constants: MassTerms | None = None) -> Accelerations:
    """Solve the stabilised equations of motion at q, qd (nbody, 3), time t (s); `constants`
    may pass `mass_terms(model)` computed once."""
    constants = mass_terms(model) if constants is None else constants
    system = constraint_system(model, q, qd, t)
    force = generalized_forces(model, q, qd, t, constants.weight).reshape(-1)
    minv = constants.inv_mass
    qd_flat = qd.reshape(-1)
    if system.phi.shape[0] == 0:
        qdd, lam, ratios = minv * force, jnp.zeros((0,), q.dtype), jnp.ones((1,), q.dtype)
        constraint_power = jnp.zeros((), q.dtype)
    else:
        # Products as broadcast-and-reduce rather than `dot`: for these small matrices XLA then
        # fuses them with their neighbours instead of calling a matrix kernel per product.
        jac = system.jac
        jqd = jnp.sum(jac * qd_flat[None, :], axis=1)
        gamma_b = system.gamma - 2.0 * model.alpha * (jqd + system.phi_t) - model.beta**2 * system.phi
        jm = jac * minv[None, :]
        schur = jnp.sum(jm[:, None, :] * jac[None, :, :], axis=-1)
        lam, ratios = solve_spd_rows(schur, jnp.sum(jm * force[None, :], axis=1) - gamma_b)
        qdd = minv * (force - jnp.sum(jac * lam[:, None], axis=0))
        constraint_power = -jnp.dot(lam, jqd)
    power = constraint_power + nonconservative_power(model, q, qd, t)
    row = jnp.argmin(ratios)
    return Accelerations(qdd.reshape(q.shape), lam, ratios[row], power, system, row)


def nonconservative_power(model: Model, q, qd, t):
    """Power (W) of the force elements' non-conservative parts (damping, actuators, loads)."""
    if not model.forces:
        return jnp.zeros((), q.dtype)
    qa, qda = augment(q), augment(qd)
    return sum(f.power_nonconservative(qa, qda, t) for f in model.forces)
