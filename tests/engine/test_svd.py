"""Singular values by one-sided Jacobi (jaxmbd._svd) against LAPACK's (numpy), and their derivative."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxmbd._svd import svd_jacobi


@pytest.mark.parametrize("shape", [(2, 2), (3, 3), (5, 4), (7, 7), (15, 15), (16, 9)])
def test_singular_values_and_vectors_match_numpy(shape):
    rng = np.random.default_rng(sum(shape))
    a = rng.normal(size=shape)
    s, v = svd_jacobi(jnp.asarray(a))
    np.testing.assert_allclose(np.asarray(s), np.linalg.svd(a, compute_uv=False), rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(np.asarray(v.T @ v), np.eye(shape[1]), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(a @ np.asarray(v), axis=0), np.asarray(s), rtol=1e-12)


def test_rank_deficient_smallest_is_zero():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(9, 4)) @ rng.normal(size=(4, 9))  # rank 4
    s, _ = svd_jacobi(jnp.asarray(a))
    np.testing.assert_allclose(np.asarray(s)[:4], np.linalg.svd(a, compute_uv=False)[:4], rtol=1e-12)
    assert np.all(np.asarray(s)[4:] < 1e-12 * float(s[0]))


def test_vmapped_batch_equals_one_by_one():
    a = jnp.asarray(np.random.default_rng(5).normal(size=(6, 15, 15)))
    batched = jax.vmap(lambda m: svd_jacobi(m)[0])(a)
    single = jnp.stack([svd_jacobi(m)[0] for m in a])
    np.testing.assert_allclose(np.asarray(batched), np.asarray(single), rtol=1e-13)


def test_smallest_singular_value_derivative_against_central_differences():
    rng = np.random.default_rng(7)
    a, da = jnp.asarray(rng.normal(size=(5, 5))), jnp.asarray(rng.normal(size=(5, 5)))
    f = lambda x: svd_jacobi(a + x * da)[0][-1]  # noqa: E731
    h = 1e-6
    fd = (f(h) - f(-h)) / (2 * h)
    assert float(jax.grad(f)(0.0)) == pytest.approx(float(fd), rel=1e-6)
