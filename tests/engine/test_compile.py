"""jaxmbd.jit: jax.jit with jaxmbd's compile options at top level, an ordinary jitted function
inside another trace; results equal to plain jax.jit's to round-off."""

import jax
import jax.numpy as jnp
import numpy as np

import jaxmbd
from jaxmbd._compile import CPU_OPTIONS

FOUR_BAR = jaxmbd.models.four_bar()


def _torque(g):
    """Motor torque (ns,) N m of the zoo four-bar's kinematic analysis under gravity g m/s^2."""
    model = FOUR_BAR.replace(gravity=jnp.stack([0.0, -g]))
    return jaxmbd.kinematics(model, 0.2, 1e-2, throw=False).driver_reactions[:, 0]


def test_compiler_options_are_accepted_by_this_backend():
    options = jaxmbd.compiler_options()
    assert options in ({}, CPU_OPTIONS) if jax.default_backend() == "cpu" else options == {}
    assert float(jax.jit(lambda x: 2.0 * x, compiler_options=options)(1.5)) == 3.0


def test_top_level_nested_and_plain_jit_agree():
    g = jnp.linspace(9.0, 10.0, 4)
    plain = np.asarray(jax.jit(jax.vmap(_torque))(g))
    tuned = np.asarray(jaxmbd.jit(jax.vmap(_torque))(g))
    nested = np.asarray(jax.jit(lambda x: 2.0 * jaxmbd.jit(jax.vmap(_torque))(x))(g))  # options cannot apply inside
    np.testing.assert_allclose(tuned, plain, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(nested, 2.0 * plain, rtol=1e-12, atol=1e-12)
    assert np.ptp(plain[:, 0]) > 0.0, "the torque depends on gravity (the batch is not one design repeated)"


def test_wraps_the_function():
    assert jaxmbd.smallest_singular_values.__doc__.startswith("Smallest singular value")
    assert jaxmbd.jit(_torque).__name__ == "_torque"
