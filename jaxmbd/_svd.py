"""Singular values of small matrices by one-sided Jacobi rotations, without LAPACK.

Used for the singularity margin of Phi_q at every instant of an analysis, which users vmap over
designs; see `_square.py` for why batched LAPACK calls are avoided. One-sided Jacobi (Hestenes)
orthogonalises the columns of a in place; the round-robin ordering applies n/2 disjoint rotations
at once, so a sweep is n - 1 vector operations. It finds small singular values to high relative
accuracy, which is what a locking-posture detector needs.
"""

import jax
import jax.numpy as jnp
import numpy as np

MAX_SWEEPS = 30


def _round_robin(n):
    """Pairs (n - 1, n/2) x 2 of column indices covering every pair once (n even)."""
    others = list(range(1, n))
    rounds = []
    for r in range(n - 1):
        order = [0] + others[r:] + others[:r]
        rounds.append([(order[k], order[n - 1 - k]) for k in range(n // 2)])
    return np.array(rounds)


def _orthogonalise(a):
    """Rotate the n columns of a (r, n) until orthogonal; returns (a V, V)."""
    n = a.shape[-1]
    size = n + n % 2
    # an odd size gets a zero column, which no rotation touches (its inner products are 0)
    w = jnp.zeros((a.shape[0], size), a.dtype).at[:, :n].set(a)
    v = jnp.eye(size, dtype=a.dtype)
    pairs = _round_robin(size)
    tol = size * jnp.finfo(a.dtype).eps

    def rotate(carry, pair):
        w, v, off = carry
        i, j = pair[:, 0], pair[:, 1]
        wi, wj = w[:, i], w[:, j]
        alpha, beta, gamma = jnp.sum(wi * wi, 0), jnp.sum(wj * wj, 0), jnp.sum(wi * wj, 0)
        scale = jnp.sqrt(alpha * beta)
        active = jnp.abs(gamma) > tol * scale
        zeta = (beta - alpha) / (2.0 * jnp.where(active, gamma, 1.0))
        t = jnp.where(zeta >= 0, 1.0, -1.0) / (jnp.abs(zeta) + jnp.sqrt(1.0 + zeta * zeta))
        t = jnp.where(active, t, 0.0)
        c = 1.0 / jnp.sqrt(1.0 + t * t)
        s = c * t
        vi, vj = v[:, i], v[:, j]
        w = w.at[:, i].set(c * wi - s * wj).at[:, j].set(s * wi + c * wj)
        v = v.at[:, i].set(c * vi - s * vj).at[:, j].set(s * vi + c * vj)
        ratio = jnp.abs(gamma) / jnp.where(scale > 0, scale, 1.0)
        return (w, v, jnp.maximum(off, jnp.max(ratio))), None

    def sweep(state):
        w, v, _, count = state
        (w, v, off), _ = jax.lax.scan(rotate, (w, v, jnp.zeros((), a.dtype)), pairs)
        return w, v, off, count + 1

    def unfinished(state):
        return (state[2] > tol) & (state[3] < MAX_SWEEPS)

    w, v, _, _ = jax.lax.while_loop(unfinished, sweep, (w, v, jnp.asarray(jnp.inf, a.dtype), 0))
    return w[:, :n], v[:n, :n]


@jax.custom_jvp
def svd_jacobi(a):
    """Singular values s (n,), largest first, and right singular vectors v (n, n) (columns,
    a v_i = s_i u_i) of a (r, n) with r >= n. Derivatives: ds_i = u_i^T da v_i; v carries none."""
    w, v = _orthogonalise(a)
    s = jnp.sqrt(jnp.sum(w * w, axis=0))
    order = jnp.argsort(-s)
    return s[order], v[:, order]


@svd_jacobi.defjvp
def _svd_jacobi_jvp(primals, tangents):
    (a,), (da,) = primals, tangents
    s, v = svd_jacobi(a)
    u = (a @ v) / jnp.where(s > 0, s, 1.0)
    ds = jnp.sum(u * (da @ v), axis=0)
    return (s, v), (ds, jnp.zeros_like(v))
