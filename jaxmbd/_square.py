"""Dense square inverses and solves without LAPACK: Gauss-Jordan elimination with partial
pivoting, computed once per matrix and reused for every right-hand side (also transposed).

XLA's CPU backend runs LAPACK solves as custom calls, and batched ones (a solve inside `vmap`)
as parallel batch kernels; two of those scheduled at once on a small thread pool can deadlock
(jaxlib 0.10 on 2 cores). The kinematic and inverse-dynamic analyses are the ones that users vmap
over designs, so their solves are plain array operations instead. The elimination is one
`fori_loop` (compiled once whatever the size) whose pivot row is picked by one-hot masks, never
gathered. Under `vmap` (at any depth: an outer vmap batches as usual) the innermost batch runs
as one elimination whose arrays hold the batch as their last axis, so that every step is a
vector operation over the whole batch.
"""

import functools

import jax
import jax.numpy as jnp


def _first_max(score):
    """Index (1, B) of the first largest entry of score (n, B) along axis 0, as floats, by two
    plain reductions (a vmapped argmax is a slow variadic reduction on a CPU)."""
    rows = jnp.arange(score.shape[0], dtype=score.dtype)[:, None]
    return jnp.min(jnp.where(score == jnp.max(score, axis=0, keepdims=True), rows, score.shape[0]), axis=0, keepdims=True)


def _inverse_batch(a, floored):
    """a^-1 (n, n, B) of a batch a (n, n, B) (batch last). A zero pivot zeroes its row of the
    result or, `floored`, every pivot below eps^2 max|a| is raised to it (a singular a then has a
    huge but finite inverse).

    In place (n x n storage, no augmented identity): step k swaps the pivot row p into row k,
    scales it by 1 / pivot and replaces column k by the multipliers -a[i, k] / pivot; the result
    inverts the row-permuted a, whose columns are then put back in the original row order."""
    n = a.shape[0]
    floor = jnp.finfo(a.dtype).eps ** 2 * jnp.maximum(jnp.max(jnp.abs(a), axis=(0, 1))[None], jnp.finfo(a.dtype).tiny)  # (1, B)
    rows = jnp.arange(n, dtype=a.dtype)[:, None]  # (n, 1)
    cols = rows.T  # (1, n)

    def step(k, state):
        x, order = state  # order[i]: the row of a now in row i
        column = jax.lax.dynamic_index_in_dim(x, k, axis=1, keepdims=False)  # (n, B)
        p = _first_max(jnp.where(rows >= k, jnp.abs(column), -1.0))
        chosen, at_k = rows == p, rows == k
        pivot = jnp.sum(jnp.where(chosen, column, 0.0), axis=0, keepdims=True)  # (1, B)
        if floored:
            pivot = jnp.where(jnp.abs(pivot) < floor, jnp.where(pivot < 0, -floor, floor), pivot)
        reciprocal = 1.0 / jnp.where(pivot == 0, jnp.inf, pivot)
        row = jnp.where(at_k, reciprocal, jnp.sum(jnp.where(chosen[:, None], x, 0.0), axis=0) * reciprocal)
        row_k = jax.lax.dynamic_index_in_dim(x, k, axis=0, keepdims=False)
        factor = jnp.where(chosen, jax.lax.dynamic_index_in_dim(column, k, keepdims=True), column)  # rows p, k swap
        swapped = jnp.where(cols[..., None] == k, 0.0, jnp.where(chosen[:, None], row_k[None], x))
        x = jnp.where(at_k[:, None], row[None], swapped - factor[:, None] * row[None])
        order_p = jnp.sum(jnp.where(chosen, order, 0.0), axis=0, keepdims=True)
        order = jnp.where(at_k, order_p, jnp.where(chosen, jax.lax.dynamic_index_in_dim(order, k, keepdims=True), order))
        return x, order

    order = jnp.broadcast_to(rows, (n, a.shape[-1]))
    x, order = jax.lax.fori_loop(0, n, step, (a, order))
    # a^-1[:, order[i]] = x[:, i]
    return jnp.sum(jnp.where((order[:, None] == cols[..., None])[None], x[:, :, None], 0.0), axis=1)


@functools.cache
def _inverse_kernel(floored):
    @jax.custom_batching.custom_vmap
    def invert(a):
        return _inverse_batch(a[..., None], floored)[..., 0]

    @invert.def_vmap
    def _(axis_size, in_batched, a):
        a = a if in_batched[0] else jnp.broadcast_to(a, (axis_size, *a.shape))
        return jnp.moveaxis(_inverse_batch(jnp.moveaxis(a, 0, -1), floored), -1, 0), True

    return invert


def inverse(a, floored=False):
    """a^-1 of a square a (n, n), without derivatives (see `solve_with_inverse`).

    A zero pivot (a singular a) zeroes its row of the result; with `floored`, pivots below
    eps^2 max|a| are raised to it instead, so a singular a gives a huge, finite inverse (and a
    smallest singular value estimate near eps^2 max|a|) instead of zeros, inf or nan."""
    return _inverse_kernel(bool(floored))(jax.lax.stop_gradient(a))


@functools.partial(jax.custom_jvp, nondiff_argnums=(3,))
def solve_with_inverse(a, a_inv, b, transpose=False):
    """x (n,) of a x = b (a^T x = b with `transpose`) for a (n, n) whose inverse a_inv was
    computed once (`inverse(a)`), differentiable in a and b: dx = a^-1 (db - da x) (a^-T and
    da^T when transposed); a_inv's own derivatives are ignored."""
    return (a_inv.T if transpose else a_inv) @ b


@solve_with_inverse.defjvp
def _solve_with_inverse_jvp(transpose, primals, tangents):
    a, a_inv, b = primals
    da, _, db = tangents
    solve, dmatrix = (a_inv.T, da.T) if transpose else (a_inv, da)
    x = solve @ b
    return x, solve @ (db - dmatrix @ x)


def solve_square(a, b):
    """Solve a x = b for a nonsingular a (n, n) and b (n,); returns x (n,). Derivatives as
    `solve_with_inverse`, never through the elimination."""
    return solve_with_inverse(a, inverse(a), b)


def smallest_singular_estimate(a_inv, u, iterations):
    """Smallest singular value s of a square a and its left singular vector (n,), from a^-1
    (n, n) by `iterations` (an int or a traced integer) steps of inverse iteration on (a a^T)^-1 = a^-T a^-1 from the unit
    vector u (n,) (e.g. the previous instant's vector along a smooth motion); returns (s, u).

    Each step costs two products with a^-1. The estimate 1 / |a^-1 u| is never below the true
    value and converges at the rate (s_min / s_next)^2 per step, fastest as a approaches
    singularity; use `svd_jacobi` where all singular values are needed."""

    def step(_, u):
        z = a_inv.T @ (a_inv @ u)
        return z / jnp.linalg.norm(z)

    u = jax.lax.fori_loop(0, iterations, step, u)
    return 1.0 / jnp.linalg.norm(a_inv @ u), u


def singular_start(n, dtype):
    """A fixed unit start vector (n,) for inverse iteration, unlikely to be orthogonal to u."""
    x = jnp.cos(1.0 + jnp.arange(n, dtype=dtype))
    return x / jnp.linalg.norm(x)
