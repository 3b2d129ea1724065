"""Symmetric positive definite solves for the Schur complement and projections."""

import jax
import jax.numpy as jnp

from ._math import gauss_jordan_spd

# Pivot ratio (see gauss_jordan_spd) below which the Schur complement counts as singular.
SINGULAR_PIVOT = 1e-12


@jax.custom_jvp
def solve_spd_rows(a, b):
    """Solve a x = b for SPD a (m, m), b (m,); returns (x, pivot ratios (m,)): each row's
    elimination pivot over its diagonal entry, near 0 for a row dependent on the rows before.
    Derivatives solve the same system again (dx = a^-1 (db - da x), transposed by
    `lax.custom_linear_solve`) instead of differentiating through the elimination; the ratios
    are diagnostics without derivatives."""
    return gauss_jordan_spd(a, b)


@solve_spd_rows.defjvp
def _solve_spd_rows_jvp(primals, tangents):
    a, b = primals
    da, db = tangents
    x, ratios = solve_spd_rows(a, b)
    dx = jax.lax.custom_linear_solve(
        lambda v: jnp.sum(a * v[None, :], axis=1),
        db - jnp.sum(da * x[None, :], axis=1),
        lambda _, rhs: gauss_jordan_spd(a, rhs)[0],
        symmetric=True,
    )
    return (x, ratios), (dx, jnp.zeros_like(ratios))


def solve_spd(a, b):
    """Solve a x = b for SPD a (m, m), b (m,); returns (x, smallest pivot ratio)."""
    x, ratios = solve_spd_rows(a, b)
    return x, jnp.min(ratios)


def min_norm_correction(jac, residual):
    """Least-norm dq with jac dq = residual, for jac (m, n) of full row rank: jac^T (jac jac^T)^-1 r."""
    if jac.shape[0] == 0:
        return jnp.zeros(jac.shape[1], jac.dtype), jnp.ones((), jac.dtype)
    y, pivot = solve_spd(jac @ jac.T, residual)
    return jac.T @ y, pivot
