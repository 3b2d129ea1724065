"""One failure contract for every analysis: arguments checked before tracing, the last good state
held after a failure with its time and cause, no non-finite result with status 0, and a warning
status (not 0) when the energy balance says the run cannot be trusted.

References are independent of the run under test: a converged RK4 run at a 20-50x smaller step
(its own convergence checked), and the energy balance of the exact solution (zero)."""

import dataclasses

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmbd
from jaxmbd import RESULTS, ModelError, SimulationError
from jaxmbd import SimulationWarning


def _spring_pendulum(k):
    """The zoo spring pendulum with spring stiffness k (N/m), assembled."""
    model = jaxmbd.load_model(jaxmbd.io.zoo_path("spring-pendulum"))
    model = eqx.tree_at(lambda m: m.forces[0].k, model, jnp.asarray(k, float))
    q, qd, converged = jaxmbd.assemble(model)
    assert bool(converged)
    return model.replace(q0=q, qd0=qd)


def _reference_angle(model, dt):
    """Rod angle (rad) at 0.5 s by RK4 at dt/2, checked against dt: they must agree to 1e-7 rad
    (RK4's error at dt/2 is then about 1e-7 / 15, far below the 1e-6 rad asked of the run)."""
    angles = [float(jaxmbd.simulate(model, 0.5, h, save_every=round(0.05 / h), solver=jaxmbd.RK4(checkpoint=False)).q[-1, 0, 2])
              for h in (dt, dt / 2)]  # fmt: skip
    assert abs(angles[0] - angles[1]) < 1e-7, angles
    return angles[1]


# ---- trust check ---------------------------------------------------------------------------------
@pytest.mark.parametrize("integrator", ["rk4", "gill"])
def test_too_coarse_step_on_stiff_spring_is_a_warning_not_success(integrator):
    """k = 1e6 N/m at dt = 5e-5 s: the run finishes with a 1e-2 rad error; it must say so."""
    model = _spring_pendulum(1e6)
    sol = jaxmbd.simulate(model, 0.5, 5e-5, solver=jaxmbd.SOLVERS[integrator], save_every=20, throw=False)
    assert int(sol.status) == RESULTS.energy_drift
    assert 0 < float(sol.t_fail) <= 0.5
    assert not bool(sol.ok) and not bool(sol.failed)
    balance = np.abs(np.asarray(jaxmbd.energy(model, sol)["balance"]))
    assert balance.max() > 0.1  # J: the drift the status reports
    with pytest.warns(SimulationWarning, match="energy balance"):
        jaxmbd.simulate(model, 0.5, 5e-5, solver=jaxmbd.SOLVERS[integrator], save_every=20)


def test_fine_step_on_stiff_spring_is_successful():
    sol = jaxmbd.simulate(_spring_pendulum(1e4), 0.5, 1e-4, save_every=10)
    assert int(sol.status) == RESULTS.successful


def test_energy_check_can_be_switched_off():
    sol = jaxmbd.simulate(_spring_pendulum(1e6), 0.5, 5e-5, save_every=20, checks=jaxmbd.Checks(energy_tolerance=None), throw=False)
    assert int(sol.status) == RESULTS.successful


@pytest.mark.slow
@pytest.mark.parametrize("k, rtol, reference_dt", [(1e4, 1e-10, 2e-5), (1e6, 1e-11, 2e-6)])
def test_kvaerno5_solves_the_stiff_spring_pendulum(k, rtol, reference_dt):
    """Within its default step budget and 1e-6 rad of a converged RK4 reference, status 0."""
    model = _spring_pendulum(k)
    reference = _reference_angle(model, reference_dt)
    sol = jaxmbd.simulate(model, 0.5, 1e-3, solver=jaxmbd.Adaptive(diffrax.Kvaerno5(), rtol=rtol, atol=rtol))
    assert int(sol.status) == RESULTS.successful
    assert abs(float(sol.q[-1, 0, 2]) - reference) < 1e-6


# ---- failures hold the last good state -----------------------------------------------------------
@pytest.mark.parametrize("integrator", ["tsit5", pytest.param("kvaerno5", marks=pytest.mark.slow)])  # the stiff one: a long study
def test_adaptive_failure_is_dated_and_holds_the_last_good_state(integrator):
    """Out of steps part-way: the time is the first saved time not reached, every later sample
    repeats the last one reached, nothing is NaN or inf."""
    model = _spring_pendulum(1e4)
    solver = dataclasses.replace(jaxmbd.SOLVERS[integrator], max_steps=60)
    sol = jaxmbd.simulate(model, 0.5, 1e-3, solver=solver, throw=False)
    assert int(sol.status) == RESULTS.max_steps_reached
    t_fail = float(sol.t_fail)
    assert 0 < t_fail < 0.5
    reached = np.asarray(sol.t) < t_fail - 1e-12
    q = np.asarray(sol.q)
    assert np.all(np.isfinite(q)) and np.all(np.isfinite(np.asarray(sol.reactions)))
    np.testing.assert_array_equal(q[~reached], np.broadcast_to(q[reached][-1], q[~reached].shape))
    with pytest.raises(SimulationError, match=r"step limit at t = 0\.\d+ s"):
        sol.raise_for_status()


def test_huge_mass_gives_a_nonfinite_failure_with_its_time_not_status_0():
    """Kinematics with a body of 1e308 kg: the driver reactions overflow at the first sample."""
    model = jaxmbd.load_model(jaxmbd.io.zoo_path("four-bar"))
    model = model.replace(mass=model.mass.at[1].set(1e308))
    sol = jaxmbd.kinematics(model, 0.5, 0.01, throw=False)
    assert int(sol.status) == RESULTS.nonfinite
    assert float(sol.t_fail) == 0.0
    with pytest.raises(SimulationError, match=r"non-finite .* at t = 0 s"):
        jaxmbd.kinematics(model, 0.5, 0.01)


def test_nonfinite_result_under_vmap_is_a_per_element_failure():
    """Inside a user's vmap the values are traced: the run itself must flag the bad element."""
    model = jaxmbd.load_model(jaxmbd.io.zoo_path("four-bar"))
    gravity = jnp.asarray([[0.0, -9.81], [0.0, jnp.nan]])
    run = jax.vmap(lambda g: jaxmbd.kinematics(model.replace(gravity=g), 0.2, 0.01, throw=False).status)
    np.testing.assert_array_equal(np.asarray(run(gravity)), [RESULTS.successful, RESULTS.nonfinite])


@pytest.mark.parametrize("save_every", [10, 1])
def test_late_nonfinite_result_holds_the_samples_before_it(save_every):
    """An applied torque that turns NaN at t = 0.3 s (passed traced, so only the run can see it):
    earlier samples stay as they were, later ones repeat the last good one, and the failure is
    dated within one save interval of 0.3 s. With one step per save the accelerations come from
    the steps themselves, with 10 they are solved again at the saved states."""
    builder = (jaxmbd.ModelBuilder().body("rod", 1.0, 1 / 12, (0.5, 0.0, 0.0))
               .revolute(("ground", "rod"), ((0.0, 0.0), (-0.5, 0.0))))  # fmt: skip
    good = jaxmbd.simulate(builder.build(), 0.6, 1e-3, save_every=save_every)
    zero = jaxmbd.PiecewiseLinear(jnp.asarray([0.0, 0.3, 0.301, 1.0]), jnp.zeros(4))
    model = builder.applied_load("rod", tz=zero).build()

    @jax.jit
    def run(values):
        torqued = eqx.tree_at(lambda m: m.forces[0].tz.values, model, values)
        return jaxmbd.simulate(torqued, 0.6, 1e-3, save_every=save_every, throw=False)

    sol = run(jnp.asarray([0.0, 0.0, jnp.nan, jnp.nan]))
    assert int(sol.status) == RESULTS.nonfinite
    assert 0.3 <= float(sol.t_fail) <= 0.3 + save_every * 1e-3
    q = np.asarray(sol.q)
    assert np.all(np.isfinite(q)) and np.all(np.isfinite(np.asarray(sol.reactions)))
    assert np.all(np.isfinite(np.asarray(sol.qdd))) and np.all(np.isfinite(np.asarray(sol.lam)))
    before = np.asarray(sol.t) < 0.3
    np.testing.assert_allclose(q[before], np.asarray(good.q)[before], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(q[~before], np.broadcast_to(q[before][-1], q[~before].shape))


# ---- arguments and model values before tracing ---------------------------------------------------
PENDULUM = "double-pendulum"


@pytest.mark.parametrize("kwargs, message", [
    (dict(t1=1.0, dt=0.0), r"dt must be positive"),
    (dict(t1=float("inf"), dt=1e-3), r"t1 must be a finite"),
    (dict(t1=1.0, dt=float("nan")), r"dt must be a finite"),
    (dict(t1=-1.0, dt=1e-3), r"need t1 > t0"),
    (dict(t1=1.0, dt=3e-3), r"whole number of steps"),
    (dict(t1=1.0, dt=1e-3, save_every=3), r"save_every=3"),
    (dict(t1=1e5, dt=1e-6), r"saved samples .* need about .*B, more than half"),
    (dict(t1=1.0, dt=1e-3, solver="rk4"), r"solver must be a jaxmbd solver"),
    (dict(t1=1.0, dt=1e-3, checks=1e-3), r"checks must be a jaxmbd.Checks"),
    (dict(t1=1.0, dt=1e-3, state0=jaxmbd.State(np.zeros((3, 3)), np.zeros((3, 3)))), r"state0.q must be \(nbody, 3\) = \(2, 3\)"),
])  # fmt: skip
def test_simulate_refuses_bad_arguments_before_tracing(kwargs, message):
    model = jaxmbd.load_model(jaxmbd.io.zoo_path(PENDULUM))
    with pytest.raises(ValueError, match=r"^simulate: .*" + message):
        jaxmbd.simulate(model, **kwargs)


@pytest.mark.parametrize("make, message", [
    (lambda: jaxmbd.Adaptive(diffrax.Tsit5(), rtol=-1.0), r"^Adaptive: rtol must be a finite positive"),
    (lambda: jaxmbd.Adaptive(diffrax.Dopri5(), atol=float("nan")), r"^Adaptive: atol must be a finite positive"),
    (lambda: jaxmbd.Adaptive(diffrax.Tsit5(), max_steps=0), r"^Adaptive: max_steps must be a finite positive"),
    (lambda: jaxmbd.Adaptive("tsit5"), r"^Adaptive: solver must be a diffrax solver"),
    (lambda: jaxmbd.RK4(unroll=0), r"^RK4: unroll must be a finite positive"),
    (lambda: jaxmbd.Gill(unroll=2.5), r"^Gill: unroll must be a positive integer"),
    (lambda: jaxmbd.Checks(max_violation=0.0), r"^Checks: max_violation must be a finite positive"),
    (lambda: jaxmbd.Checks(energy_tolerance=float("nan")), r"^Checks: energy_tolerance must be"),
    (lambda: jaxmbd.ContactMemory(ramp=-1.0), r"^ContactMemory: ramp must be a finite positive"),
    (lambda: jaxmbd.solver_named("euler"), r"^unknown integrator 'euler'; choose one of \('rk4', 'gill'"),
    (lambda: jaxmbd.State(jnp.zeros((2, 3)), jnp.zeros((2, 2))), r"^State: q and qd must both be \(nbody, 3\)"),
])  # fmt: skip
def test_options_refuse_bad_values_when_made(make, message):
    with pytest.raises(ValueError, match=message):
        make()


@pytest.mark.parametrize("kwargs, message", [
    (dict(t1=1.0, dt=0.0), r"dt must be positive"),
    (dict(t1=float("inf"), dt=0.01), r"t1 must be a finite"),
    (dict(t1=1.0, dt=0.01, tol=0.0), r"tol must be a finite positive"),
])  # fmt: skip
def test_kinematics_refuses_bad_arguments_before_tracing(kwargs, message):
    model = jaxmbd.load_model(jaxmbd.io.zoo_path("four-bar"))
    with pytest.raises(ValueError, match=r"^kinematics: .*" + message):
        jaxmbd.kinematics(model, **kwargs)


@pytest.mark.parametrize("change, message", [
    (lambda m: m.replace(gravity=jnp.asarray([0.0, jnp.nan])), r"model field \.gravity holds a non-finite value"),
    (lambda m: m.replace(alpha=jnp.asarray(-5.0)), r"Baumgarte alpha must be >= 0"),
    (lambda m: m.replace(mass=-m.mass), r"body 'rod1': mass must be positive"),
    (lambda m: m.replace(inertia=m.inertia.at[1].set(jnp.inf)), r"model field \.inertia holds a non-finite"),
])  # fmt: skip
def test_non_physical_model_values_are_refused_naming_the_field(change, message):
    model = change(jaxmbd.load_model(jaxmbd.io.zoo_path(PENDULUM)))
    with pytest.raises(ModelError, match=message):
        jaxmbd.simulate(model, 0.1, 1e-3)
