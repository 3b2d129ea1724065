"""Diagnostics along a solution: energies and the distance to singular postures."""

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ._compile import jit
from ._custom_types import Array, BodyArray, Float, RealScalarLike
from ._model import Model
from ._solution import Solution
from ._square import inverse, singular_start
from ._svd import svd_jacobi
from ._system import augment, constraint_system

# Inverse-iteration steps at the first saved time (from a fixed start) and at each later one
# (from the previous time's singular vector).
START_ITERATIONS, STEP_ITERATIONS = 30, 6


@jit
def energy(model: Model, solution: Solution) -> dict[str, Float[Array, " ns"]]:
    """Energies along a solution, each (ns,) J.

    `kinetic` 1/2 (m v^2 + J phid^2); `gravity` -m g . r; `elastic` the springs' potential;
    `total` their sum; `work` of non-conservative forces since the first saved time (dynamics
    only; a run continued from a `State` starts its `Solution.work` at that state's work);
    `balance` = total - total[0] - work, zero for an exact integration.
    """
    kinetic = 0.5 * jnp.sum(model.mass_diagonal()[None, :] * solution.qd.reshape(solution.qd.shape[0], -1) ** 2, axis=1)
    gravity = -jnp.sum(model.mass[None, :] * jnp.einsum("sbi,i->sb", solution.q[:, :, :2], model.gravity), axis=1)
    if model.forces:
        elastic = jax.vmap(lambda q: sum((f.potential(augment(q)) for f in model.forces), jnp.zeros(())))(solution.q)
    else:
        elastic = jnp.zeros_like(kinetic)
    total = kinetic + gravity + elastic
    work = solution.work - solution.work[0]
    return {
        "kinetic": kinetic,
        "gravity": gravity,
        "elastic": elastic,
        "total": total,
        "work": work,
        "balance": total - total[0] - work,
    }


@functools.partial(jit, static_argnames="threshold")
def singularity(model: Model, solution: Solution, threshold: float = 1e-3) -> dict[str, Float[Array, " ns"] | Float[Array, ""]]:
    """Smallest singular value and condition number of Phi_q (m, n), m <= n, along a solution.

    For a driven model Phi_q is square and a singular posture (a locking configuration, seed 001
    fig. 7) is where its smallest singular value collapses. Returns a dict: `sigma_min` (ns,),
    `condition` (ns,), and `first_below` the first saved time (s) with sigma_min < threshold
    (nan if none).
    """
    model = model.prepared()

    def at(t, q):
        s = jacobian_singular_values(model, q, t)
        return s[-1], s[0] / s[-1]

    smin, cond = jax.vmap(at)(solution.t, solution.q)
    below = smin < threshold
    first = jnp.where(jnp.any(below), solution.t[jnp.argmax(below)], jnp.nan)
    return {"sigma_min": smin, "condition": cond, "first_below": first}


def jacobian_singular_values(model: Model, q: BodyArray, t: RealScalarLike) -> Float[Array, " m"]:
    """Singular values (m,) of Phi_q (m, 3 nbody), m <= 3 nbody, at q (nbody, 3) and time t
    (s), largest first; differentiable (ds_i = u_i^T dPhi_q v_i). Traceable and vmappable. A
    model with splines is best passed as `model.prepared()`."""
    return svd_jacobi(constraint_system(model, q, jnp.zeros_like(q), t).jac.T)[0]


@jit
def smallest_singular_values(
    model: Model, t: Float[Array, " ns"], q: Float[Array, "ns nbody 3"], estimate: Float[Array, " ns"] | None = None
) -> Float[Array, " ns"]:
    """Smallest singular value of Phi_q (m, n), m <= n, at each of the times t (ns,) s and
    postures q (ns, nbody, 3): the singularity margin of a run (Phi_q entries are 1 or m).

    Cheaper than `singularity` (no full SVD at every time): the left singular vector u comes from
    inverse iteration with (Phi_q Phi_q^T)^-1, started at each time from the previous time's
    vector along the motion, and sigma_min = |Phi_q^T u| (never below the true value, with an
    error quadratic in the error of u). `estimate` (ns,), such upper estimates already at hand
    (`Solution.jacobian_sigma_min` of a kinematic analysis), replaces that iteration. The
    smallest of them is then recomputed exactly by the Jacobi SVD at its time. Returns (ns,).
    """
    model = model.prepared()
    m = model.nconstraints
    if m == 0:
        return jnp.full(t.shape, jnp.inf, q.dtype)

    def jacobian(ti, qi):
        return constraint_system(model, qi, jnp.zeros_like(qi), ti).jac

    def estimate_at(u, jac, iterations):
        gram_inv = inverse(jac @ jac.T, floored=True)
        for _ in range(iterations):
            z = gram_inv @ u
            u = z / jnp.linalg.norm(z)
        return u, jnp.linalg.norm(jac.T @ u)

    def at(u, x):
        u, s = estimate_at(u, jacobian(*x), STEP_ITERATIONS)
        return u, s

    if estimate is None:
        u0, _ = estimate_at(singular_start(m, q.dtype), jacobian(t[0], q[0]), START_ITERATIONS)
        _, sigma = jax.lax.scan(at, u0, (t, q))
    else:
        sigma = estimate
    k = jnp.argmin(sigma)
    return sigma.at[k].set(svd_jacobi(jacobian(t[k], q[k]).T)[0][-1])


def max_constraint_violation(solution: Solution) -> float:
    """Largest |Phi| over a solution (m or rad), as a host float."""
    return float(np.max(np.asarray(solution.position_violation)))
