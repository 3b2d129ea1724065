"""Singular values by one-sided Jacobi (jaxmbd._svd) against LAPACK's (numpy), and their derivative;
the singularity margin along a run (jaxmbd.smallest_singular_values) against LAPACK's too."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmbd
from jaxmbd._svd import svd_jacobi
from jaxmbd.fitting.sweep import Design, Variable

from helpers import constraint_jacobians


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


# ---- singularity margin along a run --------------------------------------------------------------
def _numpy_sigma_min(model, sol):
    """Smallest singular value of Phi_q at every saved time by numpy.linalg.svd (LAPACK)."""
    jacs = np.asarray(constraint_jacobians(model, sol.t, sol.q))
    return np.array([np.linalg.svd(j, compute_uv=False)[-1] for j in jacs])


KNEE_DESIGNS = {  # (lever, guide offset) m, as examples/slider-knee-sweep.toml; (0.03, 0.03) nearly locks
    "default": (0.04, 0.04), "near-locking": (0.03, 0.03), "far corner": (0.05, 0.06),
}


@pytest.mark.parametrize("source", ["inverse iteration", "kinematics estimate"])
@pytest.mark.parametrize("design", sorted(KNEE_DESIGNS))
def test_smallest_singular_values_match_numpy_svd_on_the_slider_knee(design, source):
    """At the example sweep's sampling: every time within 1e-5 relative of LAPACK's SVD, the
    minimum (the sweep's singularity margin) within 1e-12 relative, or 1e-6 where it is ~1e-8
    (where the two SVDs themselves agree to about that); from the function's own inverse
    iteration and from the kinematic analysis' estimates (`Solution.jacobian_sigma_min`)."""
    lever, guide = KNEE_DESIGNS[design]
    model = jaxmbd.models.slider_knee.slider_knee()
    pset = Design([Variable("joints.lever-pin.points_j[1]", 0, 1), Variable("joints.mount.points_i[1]", 0, 1)]).parameter_set(model)
    model = pset.apply(None, jnp.asarray([lever, guide]))
    sol = jaxmbd.kinematics(model, 6.0, 0.05, throw=False)
    reference = _numpy_sigma_min(model, sol)
    estimate = sol.jacobian_sigma_min if source == "kinematics estimate" else None
    sigma = np.asarray(jaxmbd.smallest_singular_values(model, sol.t, sol.q, estimate))
    np.testing.assert_allclose(sigma, reference, rtol=1e-5, err_msg="sigma_min at every saved time")
    assert np.all(sigma >= reference * (1 - 1e-9) - 1e-15), "the estimate is an upper bound (to round-off)"
    tight = 1e-6 if reference.min() < 1e-6 else 1e-12
    np.testing.assert_allclose(sigma.min(), reference.min(), rtol=tight, err_msg="smallest sigma_min")


def test_smallest_singular_values_of_a_rectangular_jacobian():
    """Forward dynamics of the double pendulum: Phi_q (4, 6); within 1e-6 of LAPACK's SVD (9e-8 measured)."""
    model = jaxmbd.models.double_pendulum()
    sol = jaxmbd.simulate(model, 1.0, 1e-2)
    sigma = np.asarray(jaxmbd.smallest_singular_values(model, sol.t, sol.q))
    np.testing.assert_allclose(sigma, _numpy_sigma_min(model, sol), rtol=1e-6, err_msg="sigma_min")
