"""Driver/load functions of time: Spline against SciPy's not-a-knot CubicSpline, and the exact
derivatives of Constant, Linear, Sine and Spline against autodiff of their values."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.interpolate import CubicSpline

import jaxmbd
from jaxmbd._functions import prepare_functions, stack_functions

# Two independent float64 evaluations of the same piecewise cubic (values O(1), knots O(1)).
SPLINE_TOL = 1e-12
# Closed-form derivatives vs autodiff of the value: rounding only.
AD_TOL = 1e-13


def _knots(n, rng):
    return np.cumsum(rng.uniform(0.05, 0.6, size=n)) - 0.3


@pytest.mark.parametrize("n", [2, 3, 4, 5, 9])
def test_spline_matches_scipy_not_a_knot(n):
    rng = np.random.default_rng(n)
    knots = _knots(n, rng)
    values = rng.normal(size=n)
    ref = CubicSpline(knots, values, bc_type="not-a-knot")
    spline = jaxmbd.Spline(knots, values)
    # inside, at the knots themselves, and on the extended end cubics just outside
    span = knots[-1] - knots[0]
    ts = np.concatenate([np.linspace(knots[0] - 0.1 * span, knots[-1] + 0.1 * span, 57), knots])
    f, fd, fdd = jax.jit(jax.vmap(spline))(jnp.asarray(ts))
    scale = max(1.0, np.max(np.abs(ref(ts, 2))))
    np.testing.assert_allclose(f, ref(ts), rtol=0, atol=SPLINE_TOL * max(1.0, np.max(np.abs(values))))
    np.testing.assert_allclose(fd, ref(ts, 1), rtol=0, atol=SPLINE_TOL * scale)
    np.testing.assert_allclose(fdd, ref(ts, 2), rtol=0, atol=SPLINE_TOL * scale)


def test_spline_prepared_and_stacked():
    """A prepared spline and a stack of two (as the builder batches drivers) give the same
    values as the single, unprepared ones."""
    rng = np.random.default_rng(3)
    knots = _knots(7, rng)
    s1, s2 = jaxmbd.Spline(knots, rng.normal(size=7)), jaxmbd.Spline(knots + 0.1, rng.normal(size=7))
    stacked = stack_functions([s1, s2])
    prepared = prepare_functions(stacked)
    assert prepared.m2 is not None and prepared.m2.shape == (2, 7)
    ts = jnp.asarray([knots[0] - 0.05, 0.31, knots[3], knots[-1] + 0.2])
    want = np.stack([np.asarray(s1(ts)), np.asarray(s2(ts))], axis=1)  # (3, 2, nt)
    for fn in (stacked, prepared):
        np.testing.assert_allclose(np.asarray(fn(ts)), want, rtol=0, atol=SPLINE_TOL)


FUNCTIONS = {
    "constant": jaxmbd.Constant(1.7),
    "linear": jaxmbd.Linear(value=0.4, rate=-1.3),
    "sine": jaxmbd.Sine(amplitude=0.8, omega=3.1, phase=0.4, offset=-0.2),
    "spline": jaxmbd.Spline(np.array([0.0, 0.2, 0.5, 0.6, 1.1]), np.array([0.1, -0.3, 0.4, 0.45, 0.0])),
}


@pytest.mark.parametrize("name", list(FUNCTIONS))
def test_derivatives_match_autodiff(name):
    fn = FUNCTIONS[name]
    value = lambda t: fn(t)[0]

    @jax.jit
    def evaluate(ts):
        f, fd, fdd = jax.vmap(fn)(ts)
        ad1 = jax.vmap(jax.grad(value))(ts)
        ad2 = jax.vmap(jax.grad(jax.grad(value)))(ts)
        ad_fd = jax.vmap(jax.grad(lambda t: fn(t)[1]))(ts)  # d/dt of the returned first derivative
        return fd, fdd, ad1, ad2, ad_fd

    fd, fdd, ad1, ad2, ad_fd = evaluate(jnp.linspace(-0.2, 1.3, 23))
    np.testing.assert_allclose(fd, ad1, rtol=AD_TOL, atol=AD_TOL)
    np.testing.assert_allclose(fdd, ad2, rtol=AD_TOL, atol=AD_TOL * 10)
    np.testing.assert_allclose(fdd, ad_fd, rtol=AD_TOL, atol=AD_TOL * 10)


def test_closed_forms():
    t = 0.37
    np.testing.assert_allclose(FUNCTIONS["linear"](t), (0.4 - 1.3 * t, -1.3, 0.0), rtol=0, atol=1e-15)
    a, w, p, o = 0.8, 3.1, 0.4, -0.2
    expected = (o + a * np.sin(w * t + p), a * w * np.cos(w * t + p), -a * w * w * np.sin(w * t + p))
    np.testing.assert_allclose(FUNCTIONS["sine"](t), expected, rtol=0, atol=1e-14)
    np.testing.assert_allclose(FUNCTIONS["constant"](t), (1.7, 0.0, 0.0), rtol=0, atol=0)
