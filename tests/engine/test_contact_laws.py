"""Contact force laws against their closed forms, non-negativity, the gradient at d = 0 and
central finite differences."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxmbd._contact import friction_force, normal_force

K, N_EXP, V0 = 2.0e5, 1.5, 2.0
D, RATE = 3e-3, 0.7
LAWS = {
    # law: (damping parameter, closed form at D, RATE)
    "hertz": (0.0, K * D**N_EXP),
    "hunt-crossley": (0.4, K * D**N_EXP + 0.4 * K * D**N_EXP * RATE),
    "lankarani-nikravesh": (0.6, K * D**N_EXP * (1 + 3 * (1 - 0.36) / 4 * RATE / V0)),
    "flores": (0.6, K * D**N_EXP * (1 + 8 * (1 - 0.6) / (5 * 0.6) * RATE / V0)),
}


@pytest.mark.parametrize("law", LAWS)
def test_closed_form(law):
    damping, expected = LAWS[law]
    f = normal_force(law, D, RATE, K, N_EXP, damping, approach_velocity=V0)
    assert float(f) == pytest.approx(expected, rel=1e-14)


@pytest.mark.parametrize("law", LAWS)
def test_never_negative_and_zero_outside(law):
    damping = LAWS[law][0]
    depth = jnp.linspace(-1e-3, 5e-3, 61)
    rate = jnp.linspace(-50.0, 50.0, 41)[:, None]  # fast separation drives the damped part below 0
    f = jnp.broadcast_to(normal_force(law, depth, rate, K, N_EXP, damping, approach_velocity=V0), (41, 61))
    assert bool(jnp.all(f >= 0))
    assert bool(jnp.all(f[:, depth <= 0] == 0))
    if law != "hertz":
        assert bool(jnp.any((f == 0) & (depth > 0)[None, :]))  # the clamp is exercised


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("depth", [0.0, -1e-3])
def test_gradient_zero_and_finite_at_and_outside_contact(law, depth):
    damping = LAWS[law][0]
    args = (jnp.asarray(depth), jnp.asarray(RATE), jnp.asarray(K), jnp.asarray(N_EXP), jnp.asarray(damping), jnp.asarray(V0))
    grads = jax.grad(lambda *a: normal_force(law, *a[:5], approach_velocity=a[5]), argnums=range(6))(*args)
    for g in grads:
        assert np.isfinite(float(g)) and float(g) == 0.0


@pytest.mark.parametrize("law", LAWS)
def test_gradient_matches_central_differences(law):
    damping = LAWS[law][0] or 0.3
    x0 = np.array([D, RATE, K, N_EXP, damping, V0])

    def f(x):
        return normal_force(law, x[0], x[1], x[2], x[3], x[4], approach_velocity=x[5])

    grad = np.asarray(jax.grad(f)(jnp.asarray(x0)))
    for i in range(6):
        h = 1e-6 * abs(x0[i])
        e = np.zeros(6)
        e[i] = h
        fd = (float(f(x0 + e)) - float(f(x0 - e))) / (2 * h)
        assert grad[i] == pytest.approx(fd, rel=1e-7, abs=1e-9 * abs(float(f(x0))) / abs(x0[i]))


def test_missing_approach_velocity_and_unknown_law():
    with pytest.raises(ValueError, match="approach_velocity"):
        normal_force("flores", D, RATE, K, N_EXP, 0.5)
    with pytest.raises(ValueError, match="unknown normal contact law"):
        normal_force("kelvin", D, RATE, K, N_EXP, 0.5)
    with pytest.raises(ValueError, match="unknown friction model"):
        friction_force(0.1, 10.0, 0.5, 0.01, model="coulomb")


def test_friction_closed_forms():
    v = jnp.asarray([-1.0, -0.005, 0.0, 0.002, 0.3])
    mu, n, vs = 0.6, 100.0, 0.01
    np.testing.assert_allclose(friction_force(v, n, mu, vs), -mu * n * np.tanh(np.asarray(v) / vs), rtol=1e-14)
    viscous = friction_force(v, n, mu, vs, model="viscous")
    expected = np.where(np.abs(v) < vs, -mu * n * np.asarray(v) / vs, -mu * n * np.sign(v))
    np.testing.assert_allclose(viscous, expected, rtol=1e-14, atol=0)
    # opposes slip and never exceeds mu N; finite gradient at v = 0 (the viscous slope)
    assert bool(jnp.all(viscous * v <= 0)) and bool(jnp.all(jnp.abs(viscous) <= mu * n + 1e-12))
    for model in ("tanh", "viscous"):
        g = float(jax.grad(lambda x: friction_force(x, n, mu, vs, model=model))(0.0))
        assert g == pytest.approx(-mu * n / vs, rel=1e-14)
