"""Evaluate all constraints and forces of a model at one state: Phi, Phi_q, Phi_t, gamma, Q."""

import functools
import operator
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._custom_types import BodyArray, RealScalarLike
from ._model import Model


class ConstraintSystem(NamedTuple):
    """All constraint rows at one state. phi, phi_t, gamma (m,); jac (m, 3 nbody);
    jac_i, jac_j (m, 3): each row's derivative with respect to its first and second body."""

    phi: jax.Array
    jac: jax.Array
    phi_t: jax.Array
    gamma: jax.Array
    jac_i: jax.Array
    jac_j: jax.Array


def augment(q):
    """Prepend the ground's row (zeros) to body arrays (nbody, 3) -> (nbody + 1, 3)."""
    return jnp.concatenate([jnp.zeros((1, 3), q.dtype), q])


def _onehot(indices, n):
    return np.eye(n)[np.asarray(indices, dtype=int)]


def take_rows(x, indices):
    """x[indices] for static indices, by static slices (a vmapped gather is slow on a CPU)."""
    idx = np.asarray(indices, dtype=int)
    if idx.size and np.all(np.diff(idx) == 1):
        return x[int(idx[0]) : int(idx[-1]) + 1]
    return jnp.concatenate([x[int(i) : int(i) + 1] for i in idx]) if idx.size else x[:0]


def constraint_system(model: Model, q: BodyArray, qd: BodyArray, t: RealScalarLike) -> ConstraintSystem:
    """Phi, Phi_q, Phi_t and gamma for q, qd (nbody, 3) at time t (s)."""
    n = model.nbody
    families = model.constraint_families
    if not families:
        z, z3 = jnp.zeros((0,), q.dtype), jnp.zeros((0, 3), q.dtype)
        return ConstraintSystem(z, jnp.zeros((0, 3 * n), q.dtype), z, z, z3, z3)
    qa, qda = augment(q), augment(qd)
    phis, jis, jjs, phits, gammas, rows_i, rows_j = [], [], [], [], [], [], []
    for fam in families:
        bi, bj = np.asarray(fam.body_i), np.asarray(fam.body_j)
        terms = fam.terms(take_rows(qa, bi), take_rows(qda, bi), take_rows(qa, bj), take_rows(qda, bj), t)
        phis.append(terms.phi.reshape(-1))
        phits.append(terms.phi_t.reshape(-1))
        gammas.append(terms.gamma.reshape(-1))
        jis.append(terms.jac_i.reshape(-1, 3))
        jjs.append(terms.jac_j.reshape(-1, 3))
        rows_i.append(np.repeat(bi, fam.nequations))
        rows_j.append(np.repeat(bj, fam.nequations))
    ji, jj = jnp.concatenate(jis), jnp.concatenate(jjs)
    oh_i = jnp.asarray(_onehot(np.concatenate(rows_i), n + 1)[:, 1:])
    oh_j = jnp.asarray(_onehot(np.concatenate(rows_j), n + 1)[:, 1:])
    jac = ji[:, None, :] * oh_i[:, :, None] + jj[:, None, :] * oh_j[:, :, None]
    return ConstraintSystem(
        jnp.concatenate(phis), jac.reshape(-1, 3 * n), jnp.concatenate(phits), jnp.concatenate(gammas), ji, jj
    )


def constraint_residual(model: Model, q, t):
    """Phi (m,) alone, for q (nbody, 3) at time t."""
    return constraint_system(model, q, jnp.zeros_like(q), t).phi


def gravity_forces(model: Model):
    """Weights as generalized forces (nbody, 3): [m g_x, m g_y, 0] (N)."""
    weight = model.mass[:, None] * model.gravity[None, :]
    return jnp.concatenate([weight, jnp.zeros((model.nbody, 1), weight.dtype)], axis=1)


def generalized_forces(model: Model, q: BodyArray, qd: BodyArray, t: RealScalarLike, weight: BodyArray | None = None) -> BodyArray:
    """Q (nbody, 3): gravity and all force elements, [Fx N, Fy N, torque N m about the centre].
    `weight` may pass `gravity_forces(model)` computed once outside a time loop."""
    total = gravity_forces(model) if weight is None else weight
    if model.forces:
        qa, qda = augment(q), augment(qd)
        total = total + functools.reduce(operator.add, [f.generalized(qa, qda, t) for f in model.forces])[1:]
    return total
