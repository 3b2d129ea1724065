"""Small planar geometry and linear-algebra helpers shared by the engine."""

import jax.numpy as jnp


def rotation(phi):
    """Rotation matrices A(phi), shape (..., 2, 2), from angles (...,) in rad."""
    c, s = jnp.cos(phi), jnp.sin(phi)
    return jnp.stack([jnp.stack([c, -s], -1), jnp.stack([s, c], -1)], -2)


def rotate(phi, s):
    """A(phi) s for angles (...,) and body-fixed vectors (..., 2)."""
    c, sn = jnp.cos(phi), jnp.sin(phi)
    return jnp.stack([c * s[..., 0] - sn * s[..., 1], sn * s[..., 0] + c * s[..., 1]], -1)


def perp(v):
    """Rotate vectors (..., 2) by +90 degrees: [-v_y, v_x]. B(phi) s = perp(A(phi) s)."""
    return jnp.stack([-v[..., 1], v[..., 0]], -1)


def cross(a, b):
    """Planar cross product a_x b_y - a_y b_x of vectors (..., 2)."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def safe_norm(v, eps=1e-300):
    """Euclidean norm over the last axis with a finite gradient at zero."""
    sq = jnp.sum(v * v, axis=-1)
    safe = jnp.where(sq > eps, sq, 1.0)
    return jnp.where(sq > eps, jnp.sqrt(safe), 0.0)


def cholesky_solve_small(a, b):
    """Solve a x = b for a symmetric positive definite (m, m) `a` and b (m,) or (m, k).

    The factorisation is unrolled in Python for small m, which keeps the whole step fused
    instead of calling LAPACK once per right-hand side. Returns (x, min_pivot), where
    min_pivot is the smallest Cholesky pivot squared relative to the largest diagonal entry
    (a measure of how close `a` is to singular).
    """
    m = a.shape[-1]
    vec = b.ndim == 1
    bb = b[:, None] if vec else b
    lower = [[None] * m for _ in range(m)]
    pivots = []
    for j in range(m):
        d = a[j, j] - sum(lower[j][k] * lower[j][k] for k in range(j))
        pivots.append(d)
        ljj = jnp.sqrt(jnp.where(d > 0, d, jnp.inf))
        lower[j][j] = ljj
        for i in range(j + 1, m):
            lower[i][j] = (a[i, j] - sum(lower[i][k] * lower[j][k] for k in range(j))) / ljj
    y = []
    for i in range(m):
        y.append((bb[i] - sum(lower[i][k] * y[k] for k in range(i))) / lower[i][i])
    x = [None] * m
    for i in reversed(range(m)):
        x[i] = (y[i] - sum(lower[k][i] * x[k] for k in range(i + 1, m))) / lower[i][i]
    x = jnp.stack(x, 0)
    scale = jnp.max(jnp.abs(jnp.diagonal(a)))
    min_pivot = jnp.min(jnp.stack(pivots)) / jnp.where(scale > 0, scale, 1.0)
    return (x[:, 0] if vec else x), min_pivot
