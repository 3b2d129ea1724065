"""Batching and compilation: jax.vmap of simulate over parameters and initial states equals a
Python loop of single runs (a batch of initial `State`s included); simulate, kinematics and
assemble under a user's jax.jit equal the plain calls, and under jax.vmap over model values a
loop of single calls, with structure checks still raised before tracing."""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmbd

T_END, DT, SAVE = 0.2, 1e-3, 20
# Batched and single runs are the same float64 arithmetic up to operation order.
BATCH_TOL = 1e-12


@pytest.fixture(scope="module")
def model():
    return jaxmbd.models.double_pendulum(theta1=-0.4, theta2=0.3)


def _run(model, **kw):
    return jaxmbd.simulate(model, T_END, DT, save_every=SAVE, throw=False, **kw)


def _with_masses(model, masses):
    return eqx.tree_at(lambda m: m.mass, model, masses)


def test_vmap_over_masses(model):
    masses = jnp.asarray([[1.0, 0.5], [0.7, 1.4], [2.0, 0.2]])
    batched = jax.vmap(lambda ms: _run(_with_masses(model, ms)))(masses)
    assert batched.q.shape == (3, round(T_END / DT / SAVE) + 1, 2, 3)
    for i, ms in enumerate(masses):
        single = _run(_with_masses(model, ms))
        for field in ("q", "qd", "qdd", "lam", "work"):
            np.testing.assert_allclose(getattr(batched, field)[i], getattr(single, field), rtol=BATCH_TOL, atol=BATCH_TOL)
    np.testing.assert_array_equal(batched.status, [0, 0, 0])
    # the masses do matter (a heavier tip changes the motion)
    assert np.max(np.abs(batched.q[0] - batched.q[2])) > 1e-3


def _initial_state(th1, th2, l1=1.0, l2=0.7):
    c1, s1, c2, s2 = jnp.cos(th1), jnp.sin(th1), jnp.cos(th2), jnp.sin(th2)
    return jnp.stack([
        jnp.stack([0.5 * l1 * c1, 0.5 * l1 * s1, th1]),
        jnp.stack([l1 * c1 + 0.5 * l2 * c2, l1 * s1 + 0.5 * l2 * s2, th2]),
    ])


def test_vmap_over_initial_states(model):
    angles = jnp.asarray([[-0.4, 0.3], [0.2, -1.0], [-math.pi / 2, -math.pi / 2 + 0.1]])
    q0 = jax.vmap(lambda a: _initial_state(a[0], a[1]))(angles)
    qd0 = jnp.zeros_like(q0)
    batched = jax.vmap(lambda y0: _run(model, state0=y0))(jaxmbd.State(q0, qd0, jnp.zeros(len(angles))))
    for i in range(len(angles)):
        single = _run(model, state0=jaxmbd.State(q0[i], qd0[i]))
        np.testing.assert_allclose(batched.q[i], single.q, rtol=BATCH_TOL, atol=BATCH_TOL)
        np.testing.assert_allclose(batched.lam[i], single.lam, rtol=BATCH_TOL, atol=BATCH_TOL)
        np.testing.assert_allclose(batched.q[i, 0], q0[i], atol=0)  # saved from the given start
    assert np.max(batched.position_violation) < 1e-10


def test_jit_of_simulate(model):
    plain = jaxmbd.simulate(model, T_END, DT, save_every=SAVE)
    jitted = jax.jit(lambda m: jaxmbd.simulate(m, T_END, DT, save_every=SAVE))(model)
    for field in ("t", "q", "qd", "lam", "reactions"):
        np.testing.assert_allclose(getattr(jitted, field), getattr(plain, field), rtol=BATCH_TOL, atol=BATCH_TOL)
    assert jitted.body_names == plain.body_names and jitted.reaction_names == plain.reaction_names


@pytest.fixture(scope="module")
def slider_crank():
    return jaxmbd.load_model(jaxmbd.io.zoo_path("slider-crank"))


def _with_motor_rate(model, omega):
    return eqx.tree_at(lambda m: m.drivers[0].function.rate, model, jnp.reshape(omega, model.drivers[0].function.rate.shape))


def test_jit_and_vmap_of_kinematics(slider_crank):
    """Motor rates batched: each element equals its own plain call, and the slider follows the
    closed form x = r cos(theta) + sqrt(l^2 - r^2 sin(theta)^2) (crank r = 0.1 m, rod l = 0.3 m,
    theta = 0.3 + omega t)."""
    plain = jaxmbd.kinematics(slider_crank, 1.0, 0.05)
    jitted = jax.jit(lambda m: jaxmbd.kinematics(m, 1.0, 0.05, throw=False))(slider_crank)
    for field in ("q", "qd", "qdd", "lam"):
        np.testing.assert_allclose(getattr(jitted, field), getattr(plain, field), rtol=BATCH_TOL, atol=BATCH_TOL)
    omegas = jnp.asarray([3.0, 2 * math.pi, 10.0])
    batched = jax.vmap(lambda w: jaxmbd.kinematics(_with_motor_rate(slider_crank, w), 1.0, 0.05, throw=False))(omegas)
    np.testing.assert_array_equal(batched.status, [0, 0, 0])
    for i, w in enumerate(omegas):
        single = jaxmbd.kinematics(_with_motor_rate(slider_crank, w), 1.0, 0.05)
        np.testing.assert_allclose(batched.q[i], single.q, rtol=BATCH_TOL, atol=BATCH_TOL)
        theta = 0.3 + float(w) * np.asarray(single.t)
        x = 0.1 * np.cos(theta) + np.sqrt(0.3**2 - (0.1 * np.sin(theta)) ** 2)
        np.testing.assert_allclose(batched.q[i, :, 2, 0], x, atol=1e-12)


def test_vmap_of_assemble_over_states(model):
    """A batch of rough guesses assembles onto the constraints: |Phi| and |Phi_q qd| below 1e-12."""
    guesses = model.q0[None] + jnp.asarray([0.0, 0.02, -0.03])[:, None, None]
    q, qd, converged = jax.jit(jax.vmap(lambda g: jaxmbd.assemble(model, q=g, qd=jnp.ones_like(g))))(guesses)
    assert bool(jnp.all(converged))
    for i in range(3):
        system = jaxmbd.constraint_system(model, q[i], qd[i], 0.0)
        assert float(jnp.max(jnp.abs(system.phi))) < 1e-12
        assert float(jnp.max(jnp.abs(system.jac @ qd[i].reshape(-1) + system.phi_t))) < 1e-12


def test_structure_checks_raise_under_tracing(model):
    """A free model is not a kinematic problem: the zero-dof check raises inside a user's jit."""
    with pytest.raises(jaxmbd.ModelError, match="zero degrees of freedom"):
        jax.jit(lambda m: jaxmbd.kinematics(m, 1.0, 0.01, throw=False))(model)
    with pytest.raises(ValueError, match="whole number of steps"):
        jax.jit(lambda m: jaxmbd.simulate(m, 1.0, 3e-3, throw=False))(model)
