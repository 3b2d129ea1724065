"""Small planar geometry and linear-algebra helpers shared by the engine.

The planar helpers (`rotation`, `rotate`, `perp`, `cross`) are the one copy in the project; higher
layers use them through the public module `jaxmbd.geometry`. They work on JAX and NumPy alike:
with any JAX array among the arguments (traced ones included) they compute with `jax.numpy` and
are differentiable; with only NumPy arrays, lists or floats they compute with NumPy and return
NumPy arrays (float64), so host-side code (model builders, readers, plots) neither pays JAX's
dispatch cost nor depends on `jax_enable_x64`.
"""

from typing import overload

import jax
import jax.numpy as jnp
import numpy as np
import numpy.typing as npt
from jax.typing import ArrayLike


def _namespace(*xs):
    """`jax.numpy` if any of `xs` is a JAX array (traced included), else `numpy`."""
    return jnp if any(isinstance(x, jax.Array) for x in xs) else np


@overload
def rotation(phi: jax.Array) -> jax.Array: ...
@overload
def rotation(phi: npt.ArrayLike) -> np.ndarray: ...
def rotation(phi):
    """Rotation matrices A(phi) = [[cos, -sin], [sin, cos]], shape (..., 2, 2), from angles (...,) in rad."""
    xp = _namespace(phi)
    c, s = xp.cos(phi), xp.sin(phi)
    return xp.stack([xp.stack([c, -s], -1), xp.stack([s, c], -1)], -2)


@overload
def rotate(phi: jax.Array, s: ArrayLike) -> jax.Array: ...
@overload
def rotate(phi: ArrayLike, s: jax.Array) -> jax.Array: ...
@overload
def rotate(phi: npt.ArrayLike, s: npt.ArrayLike) -> np.ndarray: ...
def rotate(phi, s):
    """A(phi) s: vectors (..., 2) (any unit; the result has the same) rotated by angles (...,) in rad."""
    xp = _namespace(phi, s)
    s = xp.asarray(s)
    c, sn, sx, sy = xp.broadcast_arrays(xp.cos(phi), xp.sin(phi), s[..., 0], s[..., 1])
    return xp.stack([c * sx - sn * sy, sn * sx + c * sy], -1)


@overload
def perp(v: jax.Array) -> jax.Array: ...
@overload
def perp(v: npt.ArrayLike) -> np.ndarray: ...
def perp(v):
    """Rotate vectors (..., 2) by +90 degrees: [-v_y, v_x]. B(phi) s = perp(A(phi) s)."""
    xp = _namespace(v)
    v = xp.asarray(v)
    return xp.stack([-v[..., 1], v[..., 0]], -1)


@overload
def cross(a: jax.Array, b: ArrayLike) -> jax.Array: ...
@overload
def cross(a: ArrayLike, b: jax.Array) -> jax.Array: ...
@overload
def cross(a: npt.ArrayLike, b: npt.ArrayLike) -> np.ndarray: ...
def cross(a, b):
    """Planar cross product a_x b_y - a_y b_x (...,) of vectors (..., 2)."""
    xp = _namespace(a, b)
    a, b = xp.asarray(a), xp.asarray(b)
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def safe_norm(v: jax.Array, eps: float = 1e-300) -> jax.Array:
    """Euclidean norm over the last axis with a finite gradient at zero."""
    sq = jnp.sum(v * v, axis=-1)
    safe = jnp.where(sq > eps, sq, 1.0)
    return jnp.where(sq > eps, jnp.sqrt(safe), 0.0)


def gauss_jordan_spd(a, b, unroll_max=12):
    """Solve a x = b for a symmetric positive definite (m, m) `a` and b (m,).

    Gauss-Jordan elimination without pivoting (stable for SPD matrices), in plain array
    operations instead of a LAPACK call (see `_square.py`): unrolled in Python up to `unroll_max`
    rows, so that the whole solve fuses into a few kernels, and a `fori_loop` above. Returns
    (x, ratios): for each row, the ratio of its elimination pivot (the LDL^T diagonal) to its
    diagonal entry, 1 for a row orthogonal to the ones before it and 0 for a linearly dependent one.
    """
    m = a.shape[-1]
    aug = jnp.concatenate([a, b[:, None]], axis=1)
    rows = jnp.arange(m)[:, None]

    def eliminate(k, aug):
        """aug with column k eliminated, and row k's pivot ratio."""
        row = jax.lax.dynamic_index_in_dim(aug, k, axis=0, keepdims=True)
        pivot = jax.lax.dynamic_index_in_dim(row, k, axis=1, keepdims=True)
        ratio = pivot[0, 0] / a[k, k]
        # A zero (or, by rounding, negative) pivot means a row dependent on the ones before:
        # drop it (x_k = 0) instead of dividing by zero, so the ratios stay finite and report it.
        row = row / jnp.where(pivot > 0, pivot, jnp.inf)
        factor = jax.lax.dynamic_index_in_dim(aug, k, axis=1, keepdims=True)
        return jnp.where(rows == k, row, aug - factor * row), ratio

    if m <= unroll_max:
        # ratios gathered in a list and stacked once: no update of an array per row
        ratios = []
        for k in range(m):
            aug, ratio = eliminate(k, aug)
            ratios.append(ratio)
        ratios = jnp.stack(ratios) if m else jnp.zeros(0, a.dtype)
    else:

        def step(k, carry):
            aug, ratios = carry
            aug, ratio = eliminate(k, aug)
            return aug, ratios.at[k].set(ratio)

        aug, ratios = jax.lax.fori_loop(0, m, step, (aug, jnp.zeros(m, a.dtype)))
    return aug[:, m], ratios
