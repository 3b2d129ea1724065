"""Reverse-mode gradients of trajectory losses through `simulate` against central finite
differences of repeated runs; checkpointing and forward mode give the same gradient, and so do
RK4's stages run in a loop.

One 1-dof model carries every kind of parameter, so that a single compiled gradient covers them:
rod 1 hinged to the ground, rod 2 hinged to rod 1's tip, an elbow motor (relative-angle driver,
Sine) between them, and a spring-damper from a ground anchor to rod 2's tip. Parameters:
masses m1, m2; the body-fixed tip point of rod 1 (the elbow, i.e. rod 1's length); spring k and
damper c; the driver's amplitude and frequency. The initial state is made consistent for every
parameter value (the driver starts at rest, at the initial elbow angle, and rod 2 sits on the
elbow), so the loss is the physical motion, not a Baumgarte transient.
"""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmbd
from helpers import central_difference, rod_inertia

T_END, DT = 0.3, 1e-3
L1, L2 = 1.0, 0.7
TH1, TH2 = -0.3, 0.4  # initial absolute angles (rad)
P0 = np.array([1.0, 0.5, 0.5 * L1, 20.0, 1.5, 0.4, 5.0])  # m1, m2, tip, k, c, amplitude, omega
NAMES = ["m1", "m2", "tip", "k", "c", "amplitude", "omega"]
# Central differences with step 1e-6 relative: truncation ~1e-12, rounding ~1e-10 relative.
FD_RTOL = 1e-6
# Components are compared to the gradient's norm as well (a component can be nearly zero).
FD_ATOL_REL = 1e-8
# Two exact derivative computations of the same discrete map: rounding only.
AD_RTOL = 1e-10


def _base():
    c1, s1, c2, s2 = math.cos(TH1), math.sin(TH1), math.cos(TH2), math.sin(TH2)
    return (
        jaxmbd.ModelBuilder(gravity=(0.0, -9.81))
        .body("rod1", 1.0, rod_inertia(1.0, L1), (0.5 * L1 * c1, 0.5 * L1 * s1, TH1))
        .body("rod2", 0.5, rod_inertia(0.5, L2), (L1 * c1 + 0.5 * L2 * c2, L1 * s1 + 0.5 * L2 * s2, TH2))
        .revolute(("ground", "rod1"), ((0.0, 0.0), (-0.5 * L1, 0.0)), name="shoulder")
        .revolute(("rod1", "rod2"), ((0.5 * L1, 0.0), (-0.5 * L2, 0.0)), name="elbow")
        .relative_angle_driver(("rod2", "rod1"), jaxmbd.Sine(0.4, 5.0, math.pi / 2, TH2 - TH1 - 0.4), name="motor")
        .spring_damper(("ground", "rod2"), ((1.2, 0.3), (0.5 * L2, 0.0)), k=20.0, c=1.5, l0=0.3, name="spring")
        .build()
    )


BASE = _base()
W = jnp.asarray(np.random.default_rng(0).normal(size=(2, 3)))


def with_params(p):
    """The model at parameters p, with its consistent initial state."""
    m1, m2, tip, k, c, amp, omega = (p[i] for i in range(7))
    model = eqx.tree_at(lambda m: m.mass, BASE, jnp.stack([m1, m2]))
    inertia = jnp.stack([m1 * L1**2 / 12, m2 * L2**2 / 12])  # uniform rods keep J = m l^2 / 12
    model = eqx.tree_at(lambda m: m.inertia, model, inertia)
    model = eqx.tree_at(lambda m: m.joints[0].points_i, model, BASE.joints[0].points_i.at[1, 0].set(tip))
    model = eqx.tree_at(lambda m: (m.forces[0].k, m.forces[0].c), model, (k, c))
    fn = BASE.drivers[0].function  # f = offset + A sin(w t + pi/2): f(0) = offset + A, f'(0) = 0
    model = eqx.tree_at(
        lambda m: (m.drivers[0].function.amplitude, m.drivers[0].function.omega, m.drivers[0].function.offset),
        model, (fn.amplitude.at[0].set(amp), fn.omega.at[0].set(omega), fn.offset.at[0].set(TH2 - TH1 - amp)),
    )
    # rod 2's centre from the elbow at rod 1's tip point (tip - (-L1/2) from the shoulder)
    elbow = (0.5 * L1 + tip) * jnp.array([math.cos(TH1), math.sin(TH1)])
    q2 = jnp.concatenate([elbow + 0.5 * L2 * jnp.array([math.cos(TH2), math.sin(TH2)]), jnp.array([TH2])])
    return model.replace(q0=model.q0.at[1].set(q2))


def loss(p, checkpoint=True, stage_loop=False):
    solver = jaxmbd.RK4(checkpoint=checkpoint, stage_loop=stage_loop)
    sol = jaxmbd.simulate(with_params(p), T_END, DT, save_every=10, solver=solver)
    return jnp.sum(sol.q[-1] * W) + 0.1 * jnp.mean(sol.qd**2) + 1e-3 * jnp.mean(sol.driver_reactions**2)


@pytest.fixture(scope="module")
def reverse():
    return np.asarray(jax.jit(jax.grad(loss))(jnp.asarray(P0)))


def test_initial_state_is_consistent():
    model = with_params(jnp.asarray(P0 * 1.1))
    sys = jaxmbd.constraint_system(model, model.q0, model.qd0, 0.0)
    assert np.max(np.abs(sys.phi)) < 1e-14
    assert np.max(np.abs(sys.jac @ model.qd0.reshape(-1) + sys.phi_t)) < 1e-14


def test_reverse_mode_matches_finite_differences(reverse):
    forward = jax.jit(loss)
    fd = central_difference(forward, P0, rel_step=1e-6)
    assert np.all(np.abs(reverse) > 1e-4), "every parameter must influence the loss"
    atol = FD_ATOL_REL * np.linalg.norm(fd)
    for name, g, f in zip(NAMES, reverse, fd):
        assert abs(g - f) <= FD_RTOL * abs(f) + atol, (name, g, f)


def test_stage_loop_derivatives_match_finite_differences():
    """With RK4's last three stages in a loop (as the swing fits run it), the forward-mode and
    reverse-mode derivatives along one direction match central differences."""
    f = lambda p: loss(p, stage_loop=True)
    direction = np.random.default_rng(1).normal(size=P0.shape) * P0
    _, forward = jax.jit(lambda p, v: jax.jvp(f, (p,), (v,)))(jnp.asarray(P0), jnp.asarray(direction))
    reverse = jax.jit(jax.grad(f))(jnp.asarray(P0)) @ direction
    step = 1e-6
    plus, minus = (float(jax.jit(f)(jnp.asarray(P0 + sign * step * direction))) for sign in (1.0, -1.0))
    fd = (plus - minus) / (2 * step)
    assert abs(fd) > 1e-3, "the direction must change the loss"
    assert abs(float(forward) - fd) <= FD_RTOL * abs(fd) and abs(float(reverse) - fd) <= FD_RTOL * abs(fd)


@pytest.mark.slow
def test_checkpoint_does_not_change_gradient(reverse):
    plain = np.asarray(jax.jit(jax.grad(lambda p: loss(p, checkpoint=False)))(jnp.asarray(P0)))
    np.testing.assert_allclose(plain, reverse, rtol=AD_RTOL, atol=AD_RTOL * np.linalg.norm(reverse))


@pytest.mark.slow  # a long study (tens of seconds): run by scripts/slow-tests
def test_forward_mode_matches_reverse_mode(reverse):
    forward = np.asarray(jax.jit(jax.jacfwd(loss))(jnp.asarray(P0)))
    np.testing.assert_allclose(forward, reverse, rtol=AD_RTOL, atol=AD_RTOL * np.linalg.norm(reverse))
