"""What a fixed-step `Solution` keeps besides the state (qdd, lam, reactions, driver reactions,
violations): with one step per save the steps' first stages supply qdd and lam, otherwise they
are solved afresh at the saved states. Both must give the same numbers at the same states, with
contact memory and bristle deflections, and the accelerations must be those of the public
`jaxmbd.accelerations` at each saved state."""

import jax.numpy as jnp
import numpy as np
import pytest

import jaxmbd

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


@pytest.mark.parametrize("law", ["flores", "hunt-crossley"])
def test_kept_outputs_equal_fresh_ones_at_the_same_states(law):
    model = striking_rod(law)
    every_step = jaxmbd.simulate(model, 0.4, 5e-4)
    every_other = jaxmbd.simulate(model, 0.4, 5e-4, save_every=2)
    assert np.any(np.asarray(every_step.contact_deflection) != 0.0), "the tip must touch the floor"
    np.testing.assert_array_equal(np.asarray(every_step.q[::2]), np.asarray(every_other.q))
    for field in FIELDS:
        kept, fresh = np.asarray(getattr(every_step, field))[::2], np.asarray(getattr(every_other, field))
        np.testing.assert_allclose(kept, fresh, rtol=1e-12, atol=1e-12 * max(1.0, float(np.max(np.abs(fresh), initial=0.0))), err_msg=field)


def test_kept_accelerations_are_the_public_ones_at_each_saved_state():
    model = jaxmbd.models.double_pendulum()
    sol = jaxmbd.simulate(model, 0.5, 1e-3)
    for i in (0, 1, 250, 499, 500):
        acc = jaxmbd.accelerations(model, sol.q[i], sol.qd[i], sol.t[i])
        np.testing.assert_allclose(np.asarray(sol.qdd[i]), np.asarray(acc.qdd), rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(np.asarray(sol.lam[i]), np.asarray(acc.lam), rtol=1e-13, atol=1e-13)
    assert float(jnp.max(jnp.abs(sol.qdd))) > 1.0
