"""Dense square solves a x = b without LAPACK: Gauss-Jordan elimination with partial pivoting.

XLA's CPU backend runs LAPACK solves as custom calls, and batched ones (a solve inside `vmap`)
as parallel batch kernels; two of those scheduled at once on a small thread pool can deadlock
(jaxlib 0.10 on 2 cores). The kinematic and inverse-dynamic analyses are the ones that users vmap
over designs, so their solves are plain array operations instead: unrolled in Python up to
`UNROLL_MAX` rows, a `fori_loop` above (which compiles in a fraction of the time of an unrolled
elimination and runs as fast from about 10 rows on).
"""

import jax
import jax.numpy as jnp

UNROLL_MAX = 8


def _eliminate(a, b):
    """x, shaped as b (n,) or (n, k), of a (n, n) x = b."""
    n = a.shape[-1]
    aug = jnp.concatenate([a, b.reshape(n, -1)], axis=1)
    rows = jnp.arange(n)

    def step(k, aug):
        column = jnp.abs(jax.lax.dynamic_index_in_dim(aug, k, axis=1, keepdims=False))
        p = jnp.argmax(jnp.where(rows >= k, column, -1.0))
        row_k = jax.lax.dynamic_index_in_dim(aug, k, axis=0, keepdims=False)
        row_p = jax.lax.dynamic_index_in_dim(aug, p, axis=0, keepdims=False)
        aug = jnp.where((rows == k)[:, None], row_p[None, :], jnp.where((rows == p)[:, None], row_k[None, :], aug))
        pivot = jax.lax.dynamic_index_in_dim(row_p, k, keepdims=False)
        # A zero pivot (singular a) zeroes the row instead of dividing by zero.
        row = row_p / jnp.where(pivot == 0, jnp.inf, pivot)
        factor = jax.lax.dynamic_index_in_dim(aug, k, axis=1, keepdims=True)
        aug = jnp.where((rows == k)[:, None], row[None, :], aug - factor * row[None, :])
        return aug

    if n <= UNROLL_MAX:
        for k in range(n):
            aug = step(k, aug)
    else:
        aug = jax.lax.fori_loop(0, n, step, aug)
    return aug[:, n:].reshape(b.shape)


@jax.custom_jvp
def solve_square(a, b):
    """Solve a x = b for a nonsingular a (n, n) and b (n,); returns x (n,).

    Derivatives solve the same system again (dx = a^-1 (db - da x), transposed with a^T by
    `lax.custom_linear_solve`) instead of differentiating through the elimination.
    """
    return _eliminate(a, b)


@solve_square.defjvp
def _solve_square_jvp(primals, tangents):
    a, b = primals
    da, db = tangents
    x = solve_square(a, b)
    dx = jax.lax.custom_linear_solve(
        lambda v: a @ v,
        db - da @ x,
        lambda _, rhs: _eliminate(a, rhs),
        lambda _, rhs: _eliminate(a.T, rhs),
    )
    return x, dx


def smallest_singular_estimate(a, iterations=3):
    """Estimate of the smallest singular value of a square a (n, n) and of its left singular
    vector u (n,), by inverse iteration on (a a^T)^-1 = a^-T a^-1 from a fixed start.

    Each iteration costs two solves instead of a full SVD. The estimate is never below the true
    value and converges fastest where it matters, as a approaches singularity (at the rate
    (s_min / s_next)^2 per iteration); use `svd_jacobi` where all singular values are needed.
    """
    n = a.shape[-1]
    x = jnp.cos(1.0 + jnp.arange(n, dtype=a.dtype))  # a fixed start, unlikely to be orthogonal to u
    x = x / jnp.linalg.norm(x)

    def iterate(_, x):
        z = _eliminate(a.T, _eliminate(a, x))
        return z / jnp.linalg.norm(z)

    u = jax.lax.fori_loop(0, iterations, iterate, x)
    return 1.0 / jnp.linalg.norm(_eliminate(a.T, u)), u
