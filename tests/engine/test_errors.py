"""Failure reporting: ModelBuilder validation, locking postures, non-finite runs, per-element
status under vmap. A failed run is reported with its status code and time and never returns
non-finite states silently: after the first failure the state is held."""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmbd
from jaxmbd import RESULTS


def _two_bodies():
    return jaxmbd.ModelBuilder().body("a", 1.0, 0.1, (0.0, 0.0, 0.0)).body("b", 1.0, 0.1, (1.0, 0.0, 0.0))


PTS = ((0.0, 0.0), (0.0, 0.0))
BUILDER_ERRORS = {
    "unknown body": (lambda b: b.revolute(("ground", "c"), PTS), r"unknown body 'c'"),
    "unknown driven body": (lambda b: b.angle_driver("rod", 0.0), r"unknown body 'rod'"),
    "unknown force body": (lambda b: b.spring_damper(("a", "x"), PTS, k=1.0), r"unknown body 'x'"),
    "duplicate body": (lambda b: b.body("a", 1.0, 1.0, (0, 0, 0)), r"duplicate body name 'a'"),
    "body named ground": (lambda b: b.body("ground", 1.0, 1.0, (0, 0, 0)), r"duplicate body name 'ground'"),
    "duplicate joint": (lambda b: b.revolute(("a", "b"), PTS, name="j").distance(("a", "b"), PTS, 1.0, name="j"),
                        r"duplicate .*name 'j'"),
    "same body twice": (lambda b: b.revolute(("a", "a"), PTS), r"two different bodies"),
    "q shape": (lambda b: b.body("c", 1.0, 1.0, (0.0, 0.0)), r"body 'c': q: expected shape \(3,\)"),
    "qd shape": (lambda b: b.body("c", 1.0, 1.0, (0, 0, 0), qd=(0, 0, 0, 0)), r"qd: expected shape \(3,\)"),
    "points shape": (lambda b: b.revolute(("a", "b"), ((0.0, 0.0),)), r"points: expected shape \(2, 2\)"),
    "axis shape": (lambda b: b.translational(("a", "b"), PTS, axis=(1.0, 0.0, 0.0)), r"axis: expected shape \(2,\)"),
    "non-finite q": (lambda b: b.body("c", 1.0, 1.0, (0.0, np.nan, 0.0)), r"finite"),
    "zero mass": (lambda b: b.body("c", 0.0, 1.0, (0, 0, 0)), r"mass must be positive"),
    "negative mass": (lambda b: b.body("c", -1.0, 1.0, (0, 0, 0)), r"mass must be positive"),
    "zero inertia": (lambda b: b.body("c", 1.0, 0.0, (0, 0, 0)), r"inertia must be positive"),
    "nan inertia": (lambda b: b.body("c", 1.0, np.nan, (0, 0, 0)), r"inertia must be positive"),
    "zero axis": (lambda b: b.translational(("a", "b"), PTS, axis=(0.0, 0.0)), r"axis must be non-zero"),
    "zero direction": (lambda b: b.point_offset_driver(("a", "b"), PTS, (0.0, 0.0), 0.1), r"direction must be non-zero"),
    "zero length": (lambda b: b.distance(("a", "b"), PTS, 0.0), r"length must be positive"),
    "bad absolute": (lambda b: b.absolute("a", fix=("x", "z")), r"fix must be distinct entries"),
    "fixing ground": (lambda b: b.absolute("ground"), r"ground is already fixed"),
    "bad coordinate": (lambda b: b.coordinate_driver("a", "z", 0.0), r"axis must be 'x' or 'y'"),
    "bad function": (lambda b: b.angle_driver("a", lambda t: t), r"function must be a jaxmbd function"),
}


@pytest.mark.parametrize("case", list(BUILDER_ERRORS))
def test_builder_validation(case):
    action, message = BUILDER_ERRORS[case]
    with pytest.raises(jaxmbd.ModelError, match=message):
        action(_two_bodies())


def test_builder_needs_a_body():
    with pytest.raises(jaxmbd.ModelError, match="at least one body"):
        jaxmbd.ModelBuilder().build()
    with pytest.raises(jaxmbd.ModelError, match=r"gravity: expected shape \(2,\)"):
        jaxmbd.ModelBuilder(gravity=(0.0, -9.81, 0.0))


# Non-Grashof four-bar (s + l = 0.6 > p + q = 0.55): the crank cannot turn fully. Driven at
# theta = 0.5 + 2 pi t it reaches a dead point where |O4 - A| = coupler + rocker.
A4, B4, C4, D4, TH0, OMEGA = 0.25, 0.2, 0.3, 0.4, 0.5, 2 * math.pi
TH_DEAD = math.acos((D4**2 + A4**2 - (B4 + C4) ** 2) / (2 * A4 * D4))
T_DEAD = (TH_DEAD - TH0) / OMEGA  # ~0.1924 s
DT_KIN = 0.01


def locking_four_bar(omega=OMEGA):
    return jaxmbd.models.four_bar(ground=D4, crank=A4, coupler=B4, rocker=C4, omega=omega, theta0=TH0)


@pytest.fixture(scope="module")
def locked_kinematics():
    return jaxmbd.kinematics(locking_four_bar(), 0.4, DT_KIN, throw=False)


def test_kinematics_past_dead_point(locked_kinematics):
    sol = locked_kinematics
    assert int(sol.status) in (RESULTS.singular_jacobian, RESULTS.newton_failed)
    t_fail = float(sol.t_fail)
    assert T_DEAD <= t_fail <= T_DEAD + DT_KIN + 1e-12, (t_fail, T_DEAD)  # the first sample past it
    t = np.asarray(sol.t)
    good = t < t_fail - 1e-12
    assert np.all(np.isfinite(sol.q)) and np.all(np.isfinite(sol.qd))
    # the state is held at the last solved posture from the failure on
    last = np.nonzero(good)[0][-1]
    np.testing.assert_array_equal(sol.q[~good], np.broadcast_to(sol.q[last], sol.q[~good].shape))
    assert np.max(sol.position_violation[good]) < 1e-12
    # near the dead point the Jacobian is close to singular: the diagnostic sees it coming
    sing = jaxmbd.singularity(locking_four_bar(), sol)
    assert float(sing["sigma_min"][last]) < 0.5 * float(sing["sigma_min"][0])
    assert np.all(np.diff(np.asarray(sing["sigma_min"][last - 5 : last + 1])) < 0)  # falling towards it


def test_kinematics_throw_names_time():
    with pytest.raises(jaxmbd.SimulationError, match=r"at t = 0\.2 s"):
        jaxmbd.kinematics(locking_four_bar(), 0.4, DT_KIN)


@pytest.fixture(scope="module")
def locked_dynamics():
    model = locking_four_bar()
    q0, qd0, ok = jaxmbd.assemble(model)
    assert bool(ok)
    return jaxmbd.simulate(model, 0.3, 1e-3, state0=jaxmbd.State(q0, qd0), throw=False)


def test_forward_dynamics_past_dead_point_fails_with_time(locked_dynamics):
    """Forward dynamics of the same driven mechanism cannot pass the dead point either: the run
    is reported as failed shortly after it, and the returned states stay finite."""
    sol = locked_dynamics
    assert int(sol.status) != RESULTS.successful
    assert T_DEAD - 0.005 <= float(sol.t_fail) <= T_DEAD + 0.005
    assert np.all(np.isfinite(sol.q)) and np.all(np.isfinite(sol.qd))
    with pytest.raises(jaxmbd.SimulationError, match=r"at t = 0\.19"):
        sol.raise_for_status()


def test_forward_dynamics_dead_point_is_reported_as_constraint_loss(locked_dynamics):
    """Passing the dead point, the pivots of the Schur complement stay well away from zero
    between steps, but the constraints are lost: the run stops with `constraint_violation` at
    the dead point and holds the last state that still satisfies the constraints."""
    sol = locked_dynamics
    assert int(sol.status) == RESULTS.constraint_violation
    assert T_DEAD - 0.005 <= float(sol.t_fail) <= T_DEAD + 0.005
    # up to the failure the constraints hold; the sample at t_fail is the first state found off
    # the constraints, and every later sample holds the last good state
    t = np.asarray(sol.t)
    before, after = t < float(sol.t_fail) - 1e-12, t > float(sol.t_fail) + 1e-12
    assert np.max(np.asarray(sol.position_violation)[before]) <= MAX_VIOLATION
    last_good = np.asarray(sol.q)[before][-1]
    np.testing.assert_array_equal(np.asarray(sol.q)[after], np.broadcast_to(last_good, np.asarray(sol.q)[after].shape))
    with pytest.raises(jaxmbd.SimulationError, match=r"constraint violation exceeded"):
        sol.raise_for_status()


MAX_VIOLATION = 1e-3  # simulate()'s default bound on max |Phi|


def test_redundant_constraint_rejected_or_reported():
    """A duplicated hinge: before tracing, simulate names it (ModelError); inside a user's jit
    the check cannot run and the run reports a singular Jacobian at t = 0 instead."""
    model = (
        jaxmbd.ModelBuilder()
        .body("rod", 1.0, 1.0 / 12, (0.5, 0.0, 0.0))
        .revolute(("ground", "rod"), ((0.0, 0.0), (-0.5, 0.0)), name="hinge")
        .revolute(("ground", "rod"), ((0.0, 0.0), (-0.5, 0.0)), name="again")
        .build()
    )
    with pytest.raises(jaxmbd.ModelError, match="again"):
        jaxmbd.simulate(model, 0.01, 1e-3)
    sol = jax.jit(lambda m: jaxmbd.simulate(m, 0.01, 1e-3, throw=False))(model)
    assert int(sol.status) == RESULTS.singular_jacobian
    assert float(sol.t_fail) == 0.0
    assert np.all(np.isfinite(sol.q)) and np.all(np.isfinite(sol.qd))
    with pytest.raises(jaxmbd.SimulationError, match=r"singular.* at t = 0 s \(constraint 'again'\)"):
        sol.raise_for_status()


T_NAN = 0.1


def _nan_after(t, q, qd):
    """A generalized force that becomes NaN after T_NAN (e.g. a broken muscle model)."""
    return jnp.where(t > T_NAN, jnp.nan, 0.0) * jnp.ones_like(q)


def _pendulum_with(fn):
    return (
        jaxmbd.ModelBuilder()
        .body("rod", 1.0, 1.0 / 12, (0.5, 0.0, 0.0))
        .revolute(("ground", "rod"), ((0.0, 0.0), (-0.5, 0.0)), name="hinge")
        .generalized_force(fn, name="broken")
        .build()
    )


def test_nonfinite_force_is_reported_and_state_held():
    dt = 1e-3
    sol = jaxmbd.simulate(_pendulum_with(_nan_after), 0.2, dt, throw=False)
    assert int(sol.status) == RESULTS.nonfinite
    t_fail = float(sol.t_fail)
    assert T_NAN < t_fail <= T_NAN + dt + 1e-12  # the end of the first step whose stages saw NaN
    for x in (sol.q, sol.qd, sol.work):
        assert np.all(np.isfinite(x)), "states are never NaN"
    t = np.asarray(sol.t)
    held = t >= t_fail - 1e-12
    last = np.nonzero(~held)[0][-1]
    np.testing.assert_array_equal(sol.q[held], np.broadcast_to(sol.q[last], sol.q[held].shape))
    np.testing.assert_array_equal(sol.qd[held], np.broadcast_to(sol.qd[last], sol.qd[held].shape))
    # before the failure the motion is the ordinary pendulum (the force was zero)
    assert np.max(sol.position_violation[~held]) < 1e-10
    with pytest.raises(jaxmbd.SimulationError, match=r"non-finite.* at t = 0\.10?1 s"):
        sol.raise_for_status()
    with pytest.raises(jaxmbd.SimulationError, match=r"t = "):
        jaxmbd.simulate(_pendulum_with(_nan_after), 0.2, dt)


def _nan_below(t, q, qd):
    """NaN once the rod has swung below phi = -1 rad."""
    return jnp.where(q[0, 2] < -1.0, jnp.nan, 0.0) * jnp.ones_like(q)


def test_vmap_status_per_element_dynamics():
    """Three releases from rest under vmap with throw=False: from 1 rad the rod stays above
    -1 rad for 0.5 s (healthy), from 0 rad it swings below -1 rad at ~0.38 s, from -1.2 rad the
    force is NaN at the start (the accelerations at t = 0 already are). Each element has its own
    status and time."""
    base = _pendulum_with(_nan_below)
    dt = 1e-3

    def run(phi0):
        q0 = jnp.stack([0.5 * jnp.cos(phi0), 0.5 * jnp.sin(phi0), phi0])[None]
        return jaxmbd.simulate(base, 0.5, dt, state0=jaxmbd.State(q0, jnp.zeros((1, 3))), save_every=10, throw=False)

    sols = jax.vmap(run)(jnp.asarray([1.0, 0.0, -1.2]))
    np.testing.assert_array_equal(sols.status, [RESULTS.successful, RESULTS.nonfinite, RESULTS.nonfinite])
    t_fail = np.asarray(sols.t_fail)
    assert np.isnan(t_fail[0])
    assert 0.3 < t_fail[1] < 0.45
    assert t_fail[2] == 0.0
    assert np.all(np.isfinite(sols.q)) and np.all(np.isfinite(sols.qd))
    # the healthy element equals its own single run
    single = run(jnp.asarray(1.0))
    np.testing.assert_allclose(sols.q[0], single.q, rtol=0, atol=1e-13)
    with pytest.raises(jaxmbd.SimulationError, match=r"element 1: .*element 2: "):
        sols.raise_for_status()


def test_vmap_status_per_element_kinematics():
    """The locking four-bar driven slowly (never reaches the dead point in 0.3 s) and quickly
    (reaches it), batched over the driver rate: statuses and times per element."""
    base = locking_four_bar()
    rate = base.drivers[0].function.rate

    def run(omega):
        model = eqx.tree_at(lambda m: m.drivers[0].function.rate, base, rate.at[0].set(omega))
        return jaxmbd.kinematics(model, 0.3, DT_KIN, throw=False)

    sols = jax.vmap(run)(jnp.asarray([2.0, OMEGA]))
    status = np.asarray(sols.status)
    assert status[0] == RESULTS.successful
    assert status[1] in (RESULTS.singular_jacobian, RESULTS.newton_failed)
    assert np.isnan(float(sols.t_fail[0])) and float(sols.t_fail[1]) == pytest.approx(0.2)
    assert np.all(np.isfinite(sols.q))
