"""Solution of an analysis and the status codes of runs that can fail."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._errors import SimulationError


class RESULTS:
    """Status codes of a run (per element under vmap)."""

    successful = 0
    singular_jacobian = 1
    newton_failed = 2
    nonfinite = 3
    max_steps_reached = 4
    constraint_violation = 5
    messages = {
        0: "successful",
        1: "the constraint Jacobian became singular (dependent constraints or a locking posture)",
        2: "the Newton-Raphson position solve did not converge",
        3: "the state became non-finite (NaN or inf)",
        4: "the adaptive integrator reached its step limit",
        5: "the constraint violation exceeded max_violation (a locking posture forced by a driver, or too large a step)",
    }


class Solution(eqx.Module):
    """Time history of an analysis.

    **Attributes** (ns = number of saved times):
    - `t` (ns,) s; `q`, `qd`, `qdd` (ns, nbody, 3) [x m, y m, phi rad] and rates.
    - `lam` (ns, m) Lagrange multipliers, rows as `Model.row_names()`.
    - `reactions` (ns, nconstraint, 2, 3): each constraint's force and torque on its first and
      second body, global frame [Fx N, Fy N, Tz N m about the centre of mass];
      `reactions_local` the same in each body's frame; names in `reaction_names`.
    - `driver_reactions` (ns, ndriver): force (N) or torque (N m) each driver applies along its
      coordinate; names in `driver_names`.
    - `position_violation`, `velocity_violation` (ns,): max |Phi| and max |Phi_q qd + Phi_t|.
    - `work` (ns,) J: work of non-conservative forces (dampers, actuators, loads, constraint
      forces of drivers and stabilisation) since t0; dynamics only (zeros for kinematics).
    - `status` (): a `RESULTS` code; `t_fail` (): time of the first failure (nan if none);
      `fail_row` (): constraint row that failed (-1 if unknown). After a failure the state is
      held: at the last state within `max_violation` when the constraints were lost (the sample
      at `t_fail` is then the first state found off them), else at the state where it failed.
    """

    t: jax.Array
    q: jax.Array
    qd: jax.Array
    qdd: jax.Array
    lam: jax.Array
    reactions: jax.Array
    reactions_local: jax.Array
    driver_reactions: jax.Array
    position_violation: jax.Array
    velocity_violation: jax.Array
    work: jax.Array
    status: jax.Array
    t_fail: jax.Array
    fail_row: jax.Array
    body_names: tuple[str, ...] = eqx.field(static=True)
    row_names: tuple[str, ...] = eqx.field(static=True)
    reaction_names: tuple[str, ...] = eqx.field(static=True)
    driver_names: tuple[str, ...] = eqx.field(static=True)

    @property
    def ok(self):
        return self.status == RESULTS.successful

    def raise_for_status(self):
        """Raise `SimulationError` with the time and constraint of the first failure, if any
        (host side; with a batch, for every failed element)."""
        status = np.atleast_1d(np.asarray(self.status))
        if np.all(status == RESULTS.successful):
            return self
        t_fail = np.atleast_1d(np.asarray(self.t_fail))
        rows = np.atleast_1d(np.asarray(self.fail_row))
        parts = []
        for idx in np.flatnonzero(status != RESULTS.successful):
            where = "" if status.size == 1 else f"element {idx}: "
            row = int(rows[idx])
            culprit = f" (constraint {self.row_names[row]!r})" if 0 <= row < len(self.row_names) else ""
            parts.append(f"{where}{RESULTS.messages[int(status[idx])]} at t = {t_fail[idx]:.6g} s{culprit}")
        raise SimulationError("; ".join(parts))


def first_failure(status, t_fail, fail_row, code, failed, t, row=-1):
    """Record the first failure: returns the updated (status, t_fail, fail_row)."""
    new = (status == RESULTS.successful) & failed
    return (
        jnp.where(new, code, status),
        jnp.where(new, t, t_fail),
        jnp.where(new, row, fail_row),
    )


def is_tracing(x) -> bool:
    return isinstance(x, jax.core.Tracer)


def finish(solution: Solution, throw: bool) -> Solution:
    """Apply the `throw` policy: host-side error with details, or `eqx.error_if` under tracing."""
    if not throw:
        return solution
    if is_tracing(solution.status):
        failed = solution.status != RESULTS.successful
        t = eqx.error_if(solution.t, failed, "jaxmbd analysis failed; pass throw=False and read Solution.status")
        return eqx.tree_at(lambda s: s.t, solution, t)
    return solution.raise_for_status()
