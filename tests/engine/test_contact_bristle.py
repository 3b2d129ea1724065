"""The Dahl bristle friction law against independent truth: its per-step update against the
closed form, a block pulled by a ramp force against the 1-dof bristle ODE (scipy DOP853) through
stick, saturation and sliding, the energy balance of a ball bouncing and sliding on it, reverse-
mode gradients in k_t and mu against central differences, continuation from `final_state`,
vmap over k_t, the model file and the input checks."""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import jaxmbd
from jaxmbd import contact_forces

M, R, K, KT, MU, RAMP = 1.0, 0.05, 1e5, 1e3, 0.5, 10.0  # kg, m, N/m^1.5, N/m, -, N/s
N = 10.0  # N, the block's normal force (Hertz at the depth fixed below)
DEPTH = (N / K) ** (2 / 3)
Z_MAX = MU * N / KT  # 5 mm: the ramp reaches mu N at 0.5 s
T_PULL, DT_PULL, SAVE_PULL = 0.8, 2e-3, 5


def pulled_block(kt=KT, mu=MU):
    """A block held at penetration DEPTH (y and phi fixed, so N is constant) on a bristle ground
    contact, pulled along x by the force RAMP t from rest, without gravity."""
    b = jaxmbd.ModelBuilder(gravity=(0.0, 0.0))
    b.body("block", M, 1.0, q=(0.0, R - DEPTH, 0.0))
    b.absolute("block", fix=("y", "phi"), values=(R - DEPTH, 0.0))
    b.applied_load("block", fx=jaxmbd.Linear(0.0, RAMP))
    b.ground_contact("block", (0.0, 0.0), R, K, 1.5, "hertz", mu=mu, friction="bristle", tangential_stiffness=kt, name="floor")
    return b.build()


def bristle_ode(ts):
    """Truth: x, v, z of m x'' = RAMP t - k_t clip(z), dz/dt = v - |v| z / z_max (written out
    here), by scipy DOP853 at tight tolerances."""
    def rhs(t, y):
        return [y[1], (RAMP * t - KT * np.clip(y[2], -Z_MAX, Z_MAX)) / M, y[1] - abs(y[1]) * y[2] / Z_MAX]

    return solve_ivp(rhs, (0.0, ts[-1]), [0.0, 0.0, 0.0], t_eval=ts, method="DOP853", rtol=1e-12, atol=1e-14, max_step=1e-3).y


@pytest.fixture(scope="module")
def pull():
    model = pulled_block()
    return model, jaxmbd.simulate(model, T_PULL, DT_PULL, save_every=SAVE_PULL)


def test_step_is_the_closed_form():
    """z after a slip dx at constant z_max: sgn(dx) z_max + (z0 - sgn(dx) z_max) exp(-|dx| / z_max);
    composing steps equals one step (the exact solution's semigroup property)."""
    z0, z_max = np.array([0.0, 0.002, -0.004, 0.01]), 0.005
    for dx in (1e-3, -2e-3, 0.0):
        s = np.sign(dx)
        expected = s * z_max + (np.clip(z0, -z_max, z_max) - s * z_max) * np.exp(-abs(dx) / z_max)
        np.testing.assert_allclose(jaxmbd.bristle_step(z0, dx, z_max), expected, rtol=1e-14, atol=1e-18)
    twice = jaxmbd.bristle_step(jaxmbd.bristle_step(z0, 1e-3, z_max), 2e-3, z_max)
    np.testing.assert_allclose(twice, jaxmbd.bristle_step(z0, 3e-3, z_max), rtol=1e-13)
    assert np.all(np.asarray(jaxmbd.bristle_step(z0, 1e-3, 0.0)) == 0.0)  # open contact: unstretched
    # the slope at dx = 0+ is 1 - z0 / z_max, finite where z_max = 0
    slope = jax.grad(lambda dx: jaxmbd.bristle_step(0.002, dx, z_max))(0.0)
    assert float(slope) == pytest.approx(1.0 - 0.002 / z_max, rel=1e-12)
    assert np.isfinite(jax.grad(lambda m: jaxmbd.bristle_step(0.002, 1e-3, m))(0.0))


def test_pulled_block_follows_the_bristle_ode(pull):
    """Stick (F = -k_t x to first order from rest), saturation at mu N and sliding, against the
    scipy truth; RK4 with the exact per-stage update converges at second order (measured max
    |F| errors 4.9e-4, 1.2e-4, 3.1e-5 N at dt = 2, 1, 0.5 ms)."""
    model, sol = pull
    x, _, z = bristle_ode(np.asarray(sol.t))
    force = np.asarray(contact_forces(model, sol)["floor"][0][:, 0])
    np.testing.assert_allclose(force, -KT * z, atol=1e-3)
    np.testing.assert_allclose(np.asarray(sol.contact_deflection[:, 0]), z, atol=1e-6)
    np.testing.assert_allclose(np.asarray(sol.q[:, 0, 0]), x, atol=1e-5)
    early = np.asarray(sol.t) <= 0.1
    np.testing.assert_allclose(force[early], -KT * x[early], atol=0.02 * MU * N)  # the stick phase: a spring
    assert force[-1] == pytest.approx(-MU * N, rel=1e-6)  # saturated: Coulomb
    assert x[-1] > 10 * Z_MAX  # the block slid


def test_gill_steps_match_the_bristle_ode():
    model = pulled_block()
    sol = jaxmbd.simulate(model, T_PULL, DT_PULL, save_every=SAVE_PULL, solver=jaxmbd.Gill())
    _, _, z = bristle_ode(np.asarray(sol.t))
    np.testing.assert_allclose(np.asarray(sol.contact_deflection[:, 0]), z, atol=1e-6)


def test_adaptive_solver_integrates_the_dahl_ode():
    model = pulled_block()
    sol = jaxmbd.simulate(model, 0.6, 0.01, solver=jaxmbd.Adaptive(diffrax.Tsit5(), rtol=1e-9, atol=1e-9))
    x, _, z = bristle_ode(np.asarray(sol.t))
    np.testing.assert_allclose(np.asarray(sol.contact_deflection[:, 0]), z, atol=1e-7)
    np.testing.assert_allclose(np.asarray(sol.q[:, 0, 0]), x, atol=1e-7)


def test_energy_balance_of_a_bouncing_sliding_ball():
    """A spinning ball thrown onto the ground (Hunt-Crossley, bristle friction): kinetic +
    potential - work stays constant (measured 9.5e-7 J, the RK4 error at the contact's onset
    and release), while friction and damping take over 0.5 J of the 1.6 J kinetic energy."""
    b = jaxmbd.ModelBuilder()
    b.body("ball", M, 0.4 * M * R**2, q=(0.0, R + 0.01, 0.0), qd=(1.5, -1.0, 5.0))
    b.ground_contact("ball", (0.0, 0.0), R, 1e6, 1.5, "hunt-crossley", 0.2, mu=0.6, friction="bristle",
                     tangential_stiffness=2e4, name="floor")  # fmt: skip
    model = b.build()
    sol = jaxmbd.simulate(model, 0.15, 1e-4, save_every=10)
    e = jaxmbd.energy(model, sol)
    assert float(-e["work"][-1]) > 0.5  # J dissipated by friction and damping
    assert float(jnp.max(jnp.abs(e["balance"]))) < 1e-5
    assert np.any(np.asarray(sol.contact_deflection) != 0.0) and float(sol.contact_deflection[-1, 0]) == 0.0


def pulled_x_loss(params):
    kt, mu = params
    model = eqx.tree_at(lambda m: (m.forces[1].tangential_stiffness, m.forces[1].mu), pulled_block(), (kt, mu))
    sol = jaxmbd.simulate(model, 0.6, 5e-3, save_every=20, throw=False)
    return jnp.sum(sol.q[:, 0, 0] ** 2)


@pytest.mark.slow
def test_gradient_in_kt_and_mu_matches_central_differences():
    p = jnp.array([KT, MU])
    ad = np.asarray(jax.grad(pulled_x_loss)(p))
    fd = []
    for i, h in enumerate((1.0, 1e-4)):
        step = jnp.zeros(2).at[i].set(h)
        fd.append((float(pulled_x_loss(p + step)) - float(pulled_x_loss(p - step))) / (2 * h))
    np.testing.assert_allclose(ad, fd, rtol=1e-5)
    assert ad[0] < 0 and ad[1] < 0  # a stiffer, grippier bristle holds the block back


def test_run_continues_from_its_final_state(pull):
    model, whole = pull
    first = jaxmbd.simulate(model, 0.4, DT_PULL, save_every=SAVE_PULL)
    second = jaxmbd.simulate(model, T_PULL, DT_PULL, t0=0.4, state0=first.final_state, save_every=SAVE_PULL)
    assert float(first.final_state.deflection[0]) > 0.0
    np.testing.assert_allclose(second.contact_deflection, whole.contact_deflection[-second.t.shape[0]:], rtol=1e-10, atol=1e-15)
    np.testing.assert_allclose(second.q, whole.q[-second.t.shape[0]:], rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(second.work, whole.work[-second.t.shape[0]:], rtol=1e-10, atol=1e-12)


@pytest.mark.slow
def test_vmap_over_tangential_stiffness():
    kts = jnp.array([5e2, 1e3, 2e3])

    def final_x(kt):
        model = eqx.tree_at(lambda m: m.forces[1].tangential_stiffness, pulled_block(), kt)
        return jaxmbd.simulate(model, 0.3, 5e-3, save_every=60, throw=False).q[-1, 0, 0]

    batched = jax.vmap(final_x)(kts)
    np.testing.assert_allclose(batched, [float(final_x(k)) for k in kts], rtol=1e-12)
    assert np.all(np.diff(np.asarray(batched)) < 0)


def test_model_file_round_trip_and_errors():
    model = pulled_block(kt=750.0)
    text = jaxmbd.dump_model(model)
    assert 'friction = "bristle"' in text and "tangential_stiffness = 750.0" in text
    again = jaxmbd.loads_model(text)
    floor = again.forces[-1]
    assert (floor.friction, float(floor.tangential_stiffness)) == ("bristle", 750.0)
    assert jaxmbd.dump_model(again) == text
    with pytest.raises(jaxmbd.ModelError, match=r"contact\[0\] \('floor'\): tangential_stiffness"):
        jaxmbd.loads_model(text.replace("tangential_stiffness = 750.0", 'tangential_stiffness = "stiff"'))
    with pytest.raises(jaxmbd.ModelError, match=r"contact\[0\] \('floor'\): tangential_stiffness must be positive"):
        jaxmbd.loads_model(text.replace("tangential_stiffness = 750.0", "tangential_stiffness = -1.0"))


@pytest.mark.parametrize("kt, message", [(0.0, " must be positive"), (float("inf"), ": values must be finite")])
def test_tangential_stiffness_checked(kt, message):
    b = jaxmbd.ModelBuilder().body("foot", 1.0, 0.01, q=(0.0, 0.0, 0.0))
    with pytest.raises(jaxmbd.ModelError, match=f"contact 'c': tangential_stiffness{message}"):
        b.ground_contact("foot", (0.0, 0.0), 0.02, 1e5, friction="bristle", tangential_stiffness=kt, name="c")
    model = eqx.tree_at(lambda m: m.forces[1].tangential_stiffness, pulled_block(), jnp.asarray(-5.0))
    with pytest.raises(jaxmbd.ModelError, match="simulate: contact 'floor': tangential_stiffness must be positive"):
        jaxmbd.simulate(model, 0.01, DT_PULL)
    with pytest.raises(ValueError, match="state0.deflection must be None or"):
        jaxmbd.simulate(pulled_block(), 0.01, DT_PULL, state0=jaxmbd.State(pulled_block().q0, pulled_block().qd0, deflection=jnp.zeros(2)))
    with pytest.raises(ValueError, match="use bristle_force and bristle_step"):
        jaxmbd.friction_force(0.1, 1.0, 0.5, 0.01, "bristle")
