"""The dynamic state that `simulate` integrates."""

import equinox as eqx
import jax
import jax.numpy as jnp


class State(eqx.Module):
    """The state of a forward-dynamics run at one time (a pytree; with a leading (ns,) axis in
    `Solution.state`).

    **Attributes:**
    - `q`, `qd`: (nbody, 3) [x m, y m, phi rad] and their rates.
    - `work`: () J, work of the non-conservative forces since the run's start.
    - `memory`: (nmemory,) m/s, the approach velocity that each Lankarani-Nikravesh or Flores
      contact holds while closed (docs/contact.md); None for a model without such contacts.
    - `deflection`: (ndeflection,) m, the bristle deflection z of each contact with
      `friction="bristle"` (docs/contact.md); None for a model without such contacts.

    As the initial state of `simulate` (`state0`), `memory` None on a model with memory
    contacts starts each from the contact's state (`approach_velocity` if already closed, else
    the current penetration rate), `deflection` None each bristle from its contact's
    `deflection`, and `work` (default 0) is the value the work history starts
    from, so that `simulate(..., state0=solution.final_state)` continues a run.
    """

    q: jax.Array
    qd: jax.Array
    work: jax.Array | float = 0.0
    memory: jax.Array | None = None
    deflection: jax.Array | None = None

    def __check_init__(self):
        q, qd = jnp.shape(self.q), jnp.shape(self.qd)
        if len(q) < 2 or q[-1] != 3 or q != qd:
            raise ValueError(f"State: q and qd must both be (nbody, 3), got q {q} and qd {qd}")

