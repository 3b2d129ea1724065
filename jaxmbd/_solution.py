"""Solution of an analysis and the status codes of runs that can fail."""

import os
import pathlib
import warnings
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, ClassVar

import equinox as eqx
import jax
import jax.core
import jax.numpy as jnp
import numpy as np

from ._custom_types import Array, ArrayLike, Bool
from ._errors import SimulationError, SimulationWarning
from ._state import State
from .files import write_csv

if TYPE_CHECKING:
    import pandas

    from ._model import Model


class RESULTS:
    """Status codes of a run (per element under vmap), their `messages` and the `hints` that
    `Solution.raise_for_status` appends (what to try next).

    Codes in `warnings` mark a run that finished but cannot be trusted to its stated tolerance:
    `raise_for_status` issues a `SimulationWarning` for them instead of raising."""

    successful = 0
    singular_jacobian = 1
    newton_failed = 2
    nonfinite = 3
    max_steps_reached = 4
    constraint_violation = 5
    energy_drift = 6
    solver_failed = 7
    warnings = (energy_drift,)
    is_failure: ClassVar[Callable[[Any], Any]]  # the module function is_failure, assigned below
    messages = {
        0: "successful",
        1: "the constraint Jacobian became singular (dependent constraints or a locking posture)",
        2: "the Newton-Raphson position solve did not converge",
        3: "the state or a result derived from it (accelerations, multipliers, reactions) became non-finite (NaN or inf)",
        4: "the adaptive integrator reached its step limit",
        5: "the constraint violation exceeded max_violation (a locking posture forced by a driver, or too large a step)",
        6: "the energy balance error exceeded energy_tolerance times the run's energy scale (the result is less accurate than that)",
        7: "the adaptive integrator failed (its step size collapsed or its implicit solve did not converge)",
    }
    hints = {
        1: "run with throw=False and look at jaxmbd.singularity(model, solution)['sigma_min'] to see the lock coming; "
        "change the drivers' range or the geometry, or remove dependent constraints",
        2: "the driven motion leaves the reachable range or passes a dead point: check the driver functions and q_guess, "
        "or look at jaxmbd.singularity(model, solution) with throw=False",
        3: "try a smaller dt or an adaptive solver (solver=jaxmbd.SOLVERS['tsit5'], or 'kvaerno5' for stiff, well-damped "
        "springs and contacts), or check the parameters and forces for non-finite or huge values",
        4: "raise max_steps or loosen rtol/atol of jaxmbd.Adaptive; 'kvaerno5' helps a stiff, well-damped model, while a stiff, lightly "
        "damped spring needs steps that resolve its oscillation with any solver",
        5: "try a smaller dt, solver=jaxmbd.RK4(project=True) or larger alpha/beta; if a driver forces a locking posture, change its range",
        6: "use a smaller dt (fixed steps) or tighter rtol/atol (adaptive) until the balance error is below the "
        "tolerance; jaxmbd.energy(model, solution)['balance'] shows it along the run",
        7: "loosen rtol/atol or change the solver; check the model for a discontinuity at t_fail",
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
    - `contact_memory` (ns, nmemory) m/s: the approach velocity each Lankarani-Nikravesh or
      Flores contact used at each saved time (dynamics of models with such contacts; else None).
    - `contact_deflection` (ns, ndeflection) m: the deflection of each bristle-friction contact
      at each saved time (dynamics of models with such contacts; else None).
    - `state`: the saved states as one `State` of (ns, ...) histories; `final_state` the last
      one, to continue the run from (`simulate(..., state0=solution.final_state)`).
    - `jacobian_sigma_min` (ns,): an upper estimate of the smallest singular value of the square
      Phi_q at each saved time (Phi_q entries are 1 or m; kinematic analysis only, else None),
      from one step of inverse iteration per instant on the analysis' own Phi_q^-1, started
      from the previous instant's singular vector: tight near a singular posture, where
      inverse iteration converges fastest; `jaxmbd.smallest_singular_values` iterates further.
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
    contact_memory: jax.Array | None = None
    contact_deflection: jax.Array | None = None
    jacobian_sigma_min: jax.Array | None = None

    @property
    def state(self) -> State:
        """The saved states (q, qd, work, contact memory and deflection), each with the leading (ns,) axis."""
        return State(self.q, self.qd, self.work, self.contact_memory, self.contact_deflection)

    @property
    def final_state(self) -> State:
        """The state at the last saved time (per element under vmap)."""
        last = (slice(None),) * (self.t.ndim - 1) + (-1,)
        return jax.tree.map(lambda x: x[last], self.state)

    @property
    def ok(self) -> Bool[Array, "*batch"]:
        """True where the run succeeded with no warning."""
        return self.status == RESULTS.successful

    @property
    def failed(self) -> Bool[Array, "*batch"] | np.ndarray:
        """True where the run failed (a warning status is not a failure)."""
        return is_failure(self.status)

    def raise_for_status(self) -> "Solution":
        """Raise `SimulationError` with the time and constraint of the first failure, if any, and
        warn (`SimulationWarning`) for runs with a warning status (host side; with a batch, for
        every such element)."""
        status = np.atleast_1d(np.asarray(self.status))
        failed = np.asarray(is_failure(status))
        warned = (status != RESULTS.successful) & ~failed
        if np.any(warned):
            warnings.warn(self._describe(status, warned), SimulationWarning, stacklevel=2)
        if np.any(failed):
            raise SimulationError(self._describe(status, failed))
        return self

    def _describe(self, status, which):
        """One message for the elements `which` of a (batched) status: what, when, where, what to do."""
        t_fail = np.atleast_1d(np.asarray(self.t_fail))
        rows = np.atleast_1d(np.asarray(self.fail_row))
        parts = []
        for idx in np.flatnonzero(which):
            where = "" if status.size == 1 else f"element {idx}: "
            row = int(rows[idx])
            culprit = f" (constraint {self.row_names[row]!r})" if 0 <= row < len(self.row_names) else ""
            parts.append(f"{where}{RESULTS.messages[int(status[idx])]} at t = {t_fail[idx]:.6g} s{culprit}")
        hints = dict.fromkeys(RESULTS.hints[int(c)] for c in status[which] if int(c) in RESULTS.hints)
        return "; ".join(parts) + "".join(f". What to do: {h}" for h in hints)

    def __repr__(self):
        t = np.asarray(self.t)
        if is_tracing(self.t) or t.size == 0:
            return f"Solution({len(self.body_names)} bodies, {len(self.reaction_names)} constraints)"
        status = np.atleast_1d(np.asarray(self.status))
        failed = int(np.sum(status != RESULTS.successful))
        batch = f" x {t.shape[:-1]} batch" if t.ndim > 1 else ""
        if failed == 0:
            message = "successful"
        elif status.size == 1 and not bool(is_failure(status[0])):
            message = f"warning: {RESULTS.messages[int(status[0])]} from t = {float(self.t_fail):.6g} s"
        elif status.size == 1:
            message = f"{RESULTS.messages[int(status[0])]} at t = {float(self.t_fail):.6g} s (see raise_for_status())"
        else:
            message = f"{failed} of {status.size} elements failed (see raise_for_status())"
        return (
            f"Solution: t = {t.min():.6g} .. {t.max():.6g} s, {_count(t.shape[-1], 'sample')}{batch}, "
            f"{_count(len(self.body_names), 'body', 'bodies')} {list(self.body_names)}, "
            f"{_count(len(self.reaction_names), 'constraint')}, {_count(len(self.driver_names), 'driver')}\n  status: {message}"
        )

    def table(self, model: "Model | None" = None) -> dict[str, np.ndarray]:
        """Tidy columns {name: (ns,) float64}, units in the names: `t_s`; per body `<b>.x_m`,
        `<b>.y_m`, `<b>.phi_rad`, rates `<b>.xd_m_per_s`, `<b>.yd_m_per_s`, `<b>.phid_rad_per_s`
        and accelerations `<b>.xdd_m_per_s2`, ...; per constraint its global-frame reaction on
        its first (i) and second (j) body `<c>.Fx_i_N`, `<c>.Fy_i_N`, `<c>.Tz_i_Nm`, `<c>.Fx_j_N`,
        ...; per driver `<d>.reaction_Nm` (angle drivers) or `<d>.reaction_N` (others;
        `<d>.reaction_N_or_Nm` without `model`); `work_J`. One solution only, not a batch."""
        t = np.asarray(self.t, dtype=np.float64)
        if t.ndim != 1:
            raise ValueError(f"a batched solution (t of shape {t.shape}) has no single table: index one element first, e.g. jax.tree.map(lambda x: x[0], solution)")
        cols = {"t_s": t}
        for field, suffix in (("q", ("x_m", "y_m", "phi_rad")), ("qd", ("xd_m_per_s", "yd_m_per_s", "phid_rad_per_s")),
                              ("qdd", ("xdd_m_per_s2", "ydd_m_per_s2", "phidd_rad_per_s2"))):  # fmt: skip
            values = np.asarray(getattr(self, field), dtype=np.float64)
            for b, body in enumerate(self.body_names):
                cols.update({f"{body}.{name}": values[:, b, k] for k, name in enumerate(suffix)})
        reactions = np.asarray(self.reactions, dtype=np.float64)
        for c, name in enumerate(self.reaction_names):
            for side, label in enumerate("ij"):
                for k, comp in enumerate(("Fx", "Fy", "Tz")):
                    cols[f"{name}.{comp}_{label}_{'Nm' if comp == 'Tz' else 'N'}"] = reactions[:, c, side, k]
        drivers = np.asarray(self.driver_reactions, dtype=np.float64)
        for d, name in enumerate(self.driver_names):
            cols[f"{name}.reaction_{driver_unit(model, name)}"] = drivers[:, d]
        cols["work_J"] = np.asarray(self.work, dtype=np.float64)
        return cols

    def to_pandas(self, model: "Model | None" = None) -> "pandas.DataFrame":
        """`pandas.DataFrame` of `table(model)`: one row per saved time, units in column names."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("Solution.to_pandas needs pandas: pip install pandas (Solution.to_csv works without it)") from None
        return pd.DataFrame(self.table(model))

    def to_csv(self, path: str | os.PathLike[str], model: "Model | None" = None) -> pathlib.Path:
        """Write `table(model)` as CSV to `path` (header row, one row per time, floats written
        exactly: shortest strings that round-trip float64), atomically (`jaxmbd.files`).
        Needs no pandas. Returns the path."""
        cols = self.table(model)
        path = pathlib.Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        rows = (map(repr, row) for row in np.column_stack(list(cols.values())).tolist())
        write_csv(path, cols, rows, lineterminator="\n")
        return path


def _count(n, one, many=None):
    """"1 body", "3 bodies"."""
    return f"{n} {one if n == 1 else many or one + 's'}"


def driver_unit(model, name):
    """Unit suffix of a driver reaction: Nm for angle drivers, N otherwise, N_or_Nm without a model."""
    if model is None:
        return "N_or_Nm"
    family = next(g.family for g in model.drivers if name in g.names)
    return "Nm" if family in ("angle-driver", "relative-angle-driver") else "N"


def is_failure(status: ArrayLike) -> Bool[Array, "*batch"] | np.ndarray:
    """True where a status code is a failure (not successful, not a warning); NumPy in, NumPy
    out (sweep tables), JAX otherwise. Also `RESULTS.is_failure`."""
    xp = np if isinstance(status, (np.ndarray, np.generic, int)) else jnp
    status = xp.asarray(status)
    return (status != RESULTS.successful) & ~xp.isin(status, xp.asarray(RESULTS.warnings))


RESULTS.is_failure = staticmethod(is_failure)


def first_failure(status, t_fail, fail_row, code, failed, t, row: Any = -1):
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
        failed = is_failure(solution.status)
        t = eqx.error_if(solution.t, failed, "jaxmbd analysis failed; pass throw=False and read Solution.status")
        return eqx.tree_at(lambda s: s.t, solution, t)
    return solution.raise_for_status()
