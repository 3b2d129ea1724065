"""What a `Solution` keeps besides the state (qdd, lam, reactions, driver reactions,
violations): with one fixed step per save the steps' first stages supply qdd and lam, otherwise
they are solved afresh at the saved states; diffrax runs take them from the checks at the saved
states. Each must give the numbers of a fresh solve at the same states, with contact memory and
bristle deflections and for states held after a failure, and the accelerations must be those of
the public `jaxmbd.accelerations` at each saved state."""

import diffrax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmbd
from jaxmbd._integrate import evaluate_dynamics

FIELDS = ("qdd", "lam", "reactions", "reactions_local", "driver_reactions", "position_violation", "velocity_violation")


def striking_rod(law):
    """A rod hinged 35 cm above the floor, released horizontal, with a second rod hanging from
    its tip on a free hinge: the hanging rod's end, 5 cm above the floor at the start, strikes
    it through a contact of `law` with bristle friction."""
    b = jaxmbd.ModelBuilder()
    b.body("rod", 1.0, 1 / 12, q=(0.5, 0.35, 0.0))
    b.body("link", 0.5, 0.5 * 0.3**2 / 12, q=(1.0, 0.2, -np.pi / 2))
    b.revolute(("ground", "rod"), ((0.0, 0.35), (-0.5, 0.0)), name="hinge")
    b.revolute(("rod", "link"), ((0.5, 0.0), (-0.15, 0.0)), name="elbow")
    b.ground_contact("link", (0.15, 0.0), 0.02, 2e4, 1.5, law, 0.5, mu=0.6, friction="bristle", tangential_stiffness=2e3, name="tip")
    return b.build()


def assert_same_outputs(kept, fresh, rows=slice(None)):
    """Each of `FIELDS` of the Solution `kept` (its samples `rows`) equals that of `fresh`, to 1e-12
    of the field's scale."""
    for field in FIELDS:
        a, b = np.asarray(getattr(kept, field))[rows], np.asarray(getattr(fresh, field))
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * max(1.0, float(np.max(np.abs(b), initial=0.0))), err_msg=field)


@pytest.mark.parametrize("law", ["flores", "hunt-crossley"])
def test_kept_outputs_equal_fresh_ones_at_the_same_states(law):
    model = striking_rod(law)
    every_step = jaxmbd.simulate(model, 0.4, 5e-4)
    every_other = jaxmbd.simulate(model, 0.4, 5e-4, save_every=2)
    assert np.any(np.asarray(every_step.contact_deflection) != 0.0), "the tip must touch the floor"
    np.testing.assert_array_equal(np.asarray(every_step.q[::2]), np.asarray(every_other.q))
    assert_same_outputs(every_step, every_other, rows=slice(None, None, 2))


def test_kept_accelerations_are_the_public_ones_at_each_saved_state():
    model = jaxmbd.models.double_pendulum()
    sol = jaxmbd.simulate(model, 0.5, 1e-3)
    for i in (0, 1, 250, 499, 500):
        acc = jaxmbd.accelerations(model, sol.q[i], sol.qd[i], sol.t[i])
        np.testing.assert_allclose(np.asarray(sol.qdd[i]), np.asarray(acc.qdd), rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(np.asarray(sol.lam[i]), np.asarray(acc.lam), rtol=1e-13, atol=1e-13)
    assert float(jnp.max(jnp.abs(sol.qdd))) > 1.0


def _assert_fresh(model, sol):
    """Every kept field of `sol` equals a fresh solve at its saved states (times, held states)."""
    fresh = evaluate_dynamics(model.prepared(), sol.t, sol.q, sol.qd, sol.work, sol.status, sol.t_fail, sol.fail_row,
                              sol.contact_memory, sol.contact_deflection)  # fmt: skip
    assert_same_outputs(sol, fresh)


def test_adaptive_outputs_equal_fresh_ones_at_the_same_states():
    model = striking_rod("flores")
    sol = jaxmbd.simulate(model, 0.4, 1e-2, solver=jaxmbd.Adaptive(diffrax.Tsit5(), rtol=1e-9, atol=1e-9))
    assert np.any(np.asarray(sol.contact_deflection) != 0.0), "the tip must touch the floor"
    _assert_fresh(model, sol)


def test_adaptive_held_states_get_the_accelerations_of_their_own_times():
    """Out of steps part-way under a torque that grows with time: each held sample's qdd is that
    of the held state at its own saved time, as with fixed steps, not a copy of the last one's."""
    ramp = jaxmbd.PiecewiseLinear(jnp.asarray([0.0, 1.0]), jnp.asarray([0.0, 20.0]))
    model = (jaxmbd.ModelBuilder().body("rod", 1.0, 1 / 12, (0.5, 0.0, 0.0))
             .revolute(("ground", "rod"), ((0.0, 0.0), (-0.5, 0.0))).applied_load("rod", tz=ramp).build())  # fmt: skip
    sol = jaxmbd.simulate(model, 0.5, 1e-2, solver=jaxmbd.Adaptive(diffrax.Tsit5(), rtol=1e-12, atol=1e-12, max_steps=20), throw=False)
    assert int(sol.status) == jaxmbd.RESULTS.max_steps_reached
    held = np.asarray(sol.t) > float(sol.t_fail)
    assert held.sum() >= 2
    qdd = np.asarray(sol.qdd)[held, 0, 2]
    assert np.all(np.abs(np.diff(qdd)) > 1e-3), "the held samples' accelerations must follow the torque"
    _assert_fresh(model, sol)
