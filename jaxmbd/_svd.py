"""Singular values of small matrices by one-sided Jacobi rotations, without LAPACK.

Used for the singularity margin of Phi_q at every instant of an analysis, which users vmap over
designs; see `_square.py` for why batched LAPACK calls are avoided. One-sided Jacobi (Hestenes)
orthogonalises the columns of a in place; the round-robin ordering applies n/2 disjoint rotations
at once, so a sweep is n - 1 vector operations, and the columns move between rounds by static
slices (no gathers or scatters, which are slow when a batch of matrices is vmapped on a CPU). It finds small singular values to high relative
accuracy, which is what a locking-posture detector needs.
"""

import jax
import jax.numpy as jnp

MAX_SWEEPS = 30


def _rotate_pairs(top, bottom, vtop, vbottom, tol):
    """One Jacobi rotation of each column pair (top[:, k], bottom[:, k]) so that the two become
    orthogonal; the same rotation applied to the columns of V. Returns the rotated blocks and the
    largest relative inner product before the rotation."""
    alpha, beta, gamma = jnp.sum(top * top, 0), jnp.sum(bottom * bottom, 0), jnp.sum(top * bottom, 0)
    scale = jnp.sqrt(alpha * beta)
    active = jnp.abs(gamma) > tol * scale
    zeta = (beta - alpha) / (2.0 * jnp.where(active, gamma, 1.0))
    t = jnp.where(zeta >= 0, 1.0, -1.0) / (jnp.abs(zeta) + jnp.sqrt(1.0 + zeta * zeta))
    t = jnp.where(active, t, 0.0)
    c = 1.0 / jnp.sqrt(1.0 + t * t)
    s = c * t
    ratio = jnp.max(jnp.abs(gamma) / jnp.where(scale > 0, scale, 1.0))
    c, s = c[None, :], s[None, :]  # one rotation per column pair
    return c * top - s * bottom, s * top + c * bottom, c * vtop - s * vbottom, s * vtop + c * vbottom, ratio


def _tournament(top, bottom):
    """Next round of the round-robin ("chess tournament") ordering: column 0 of `top` stays, the
    others move one place around the circle top -> bottom. Static slices only, so a batch of
    matrices (vmap) runs without gathers or scatters."""
    if top.shape[1] == 1:  # a single pair: nothing moves
        return top, bottom
    new_top = jnp.concatenate([top[:, :1], bottom[:, :1], top[:, 1:-1]], axis=1)
    new_bottom = jnp.concatenate([bottom[:, 1:], top[:, -1:]], axis=1)
    return new_top, new_bottom


def _orthogonalise(a):
    """Rotate the n columns of a (r, n) until orthogonal; returns the rotated columns (r, size)
    and V (size, size), size = n rounded up to even (an odd n gets a zero column, which no
    rotation touches since its inner products are 0; its V column stays the unit vector e_n)."""
    n = a.shape[-1]
    size = n + n % 2
    half = size // 2
    w = jnp.zeros((a.shape[0], size), a.dtype).at[:, :n].set(a)
    v = jnp.eye(size, dtype=a.dtype)
    tol = size * jnp.finfo(a.dtype).eps

    def round_(carry, _):
        top, bottom, vtop, vbottom, off = carry
        top, bottom, vtop, vbottom, ratio = _rotate_pairs(top, bottom, vtop, vbottom, tol)
        top, bottom = _tournament(top, bottom)
        vtop, vbottom = _tournament(vtop, vbottom)
        return (top, bottom, vtop, vbottom, jnp.maximum(off, ratio)), None

    def sweep(state):
        top, bottom, vtop, vbottom, _, count = state
        carry = (top, bottom, vtop, vbottom, jnp.zeros((), a.dtype))
        (top, bottom, vtop, vbottom, off), _ = jax.lax.scan(round_, carry, None, length=size - 1)  # every pair meets once
        return top, bottom, vtop, vbottom, off, count + 1

    def unfinished(state):
        return (state[4] > tol) & (state[5] < MAX_SWEEPS)

    start = (w[:, :half], w[:, half:], v[:, :half], v[:, half:], jnp.asarray(jnp.inf, a.dtype), 0)
    top, bottom, vtop, vbottom, _, _ = jax.lax.while_loop(unfinished, sweep, start)
    return jnp.concatenate([top, bottom], 1), jnp.concatenate([vtop, vbottom], 1)


@jax.custom_jvp
def svd_jacobi(a):
    """Singular values s (n,), largest first, and right singular vectors v (n, n) (columns,
    a v_i = s_i u_i) of a (r, n) with r >= n. Derivatives: ds_i = u_i^T da v_i; v carries none."""
    n = a.shape[-1]
    w, v = _orthogonalise(a)
    s = jnp.sqrt(jnp.sum(w * w, axis=0))
    if v.shape[0] > n:  # the padding column (V column e_n) sorts last and is dropped
        s = jnp.where(v[n] == 1.0, -1.0, s)
    order = jnp.argsort(-s)[:n]
    return s[order], v[:n][:, order]


@svd_jacobi.defjvp
def _svd_jacobi_jvp(primals, tangents):
    (a,), (da,) = primals, tangents
    s, v = svd_jacobi(a)
    u = (a @ v) / jnp.where(s > 0, s, 1.0)[None, :]
    ds = jnp.sum(u * (da @ v), axis=0)
    return (s, v), (ds, jnp.zeros_like(v))
