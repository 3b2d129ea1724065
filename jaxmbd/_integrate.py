"""Forward dynamics: fixed-step RK4 and Runge-Kutta-Gill in a checkpointed `lax.scan`, or
diffrax's adaptive and stiff solvers over the stabilised index-1 ODE.

Models with Lankarani-Nikravesh or Flores contacts carry one memory per such contact at the end
of the state: the approach velocity, held while the contact is closed (docs/contact.md). Fixed
steps set it at each step's end (`step_memory`); diffrax solvers integrate it (`memory_rate`).
"""

import dataclasses
import functools
import math

import equinox as eqx
import jax
import jax.numpy as jnp

from ._checks import check_constraint_rank, check_history_size, check_model_values, check_positive, check_time_grid
from ._contact import (
    ContactSolution, initial_memory, memory_indices, memory_rate, step_memory, with_memory,
)
from ._diagnostics import energy
from ._dynamics import accelerations, mass_terms
from ._linalg import SINGULAR_PIVOT, min_norm_correction
from ._model import Model
from ._reactions import instant_outputs, make_solution
from ._solution import RESULTS, Solution, finish, first_failure
from ._system import constraint_system, prepare

FIXED_STEP = ("rk4", "gill")
DIFFRAX_SOLVERS = {"tsit5": "Tsit5", "dopri5": "Dopri5", "dopri8": "Dopri8", "kvaerno5": "Kvaerno5"}
INTEGRATORS = FIXED_STEP + tuple(DIFFRAX_SOLVERS)

_S2 = math.sqrt(0.5)
# Contact memory (docs/contact.md): relaxation time (s) towards the penetration rate while a
# contact is open, and penetration depth (m) over which it is frozen at impact.
MEMORY_RELAXATION = 0.01
MEMORY_RAMP = 1e-5
# Default trust check: largest energy balance error over the run's energy scale (`energy_scale`).
ENERGY_TOLERANCE = 1e-6
# Newton tolerance of the implicit (stiff) solvers, relative to the step's rtol and atol.
ROOT_TOLERANCE = 1e-3


def pack(q, qd, work, memory=None):
    """Flat integrator state (6 nbody + 1 + nmemory,): [q, qd, work of non-conservative forces,
    contact memory (nmemory,) m/s if any]."""
    parts = [q.reshape(-1), qd.reshape(-1), jnp.reshape(work, (1,))]
    return jnp.concatenate(parts if memory is None else parts + [memory])


def unpack(y, nmemory=0):
    """(q, qd, work) from a flat state (..., 6 nbody + 1 + nmemory); see `memory_of`."""
    y = y[..., : y.shape[-1] - nmemory]
    n = (y.shape[-1] - 1) // 6
    lead = y.shape[:-1]
    return y[..., : 3 * n].reshape(*lead, n, 3), y[..., 3 * n : 6 * n].reshape(*lead, n, 3), y[..., -1]


def memory_of(y, nmemory):
    """The contact memory (..., nmemory) m/s at the end of a flat state."""
    return y[..., y.shape[-1] - nmemory :]


def _rhs(model, t, y, constants=None, memory_params=(MEMORY_RELAXATION, MEMORY_RAMP)):
    """dy/dt and the step diagnostics (Schur pivot ratio, its row, max |Phi|, its row)."""
    nmemory = len(memory_indices(model))
    q, qd, _ = unpack(y, nmemory)
    memory = memory_of(y, nmemory)
    if nmemory:
        model = with_memory(model, memory)
    acc = accelerations(model, q, qd, t, constants)
    violation = jnp.abs(acc.system.phi)
    worst = jnp.argmax(violation) if violation.size else jnp.asarray(-1)
    largest = jnp.max(violation, initial=0.0)
    dmemory = memory_rate(model, q, qd, acc.qdd, memory, *memory_params) if nmemory else None
    return pack(qd, acc.qdd, acc.power, dmemory), (acc.pivot, acc.pivot_row, largest, worst)


def rk4_step(model, t, y, h, constants=None, memory_params=(MEMORY_RELAXATION, MEMORY_RAMP)):
    """One classical Runge-Kutta step of the flat state y; returns (y_next, diagnostics at t:
    Schur pivot ratio and its row, max |Phi| and its row)."""
    k1, pivot = _rhs(model, t, y, constants, memory_params)
    k2, _ = _rhs(model, t + h / 2, y + (h / 2) * k1, constants, memory_params)
    k3, _ = _rhs(model, t + h / 2, y + (h / 2) * k2, constants, memory_params)
    k4, _ = _rhs(model, t + h, y + h * k3, constants, memory_params)
    return y + (h / 6) * (k1 + 2 * k2 + 2 * k3 + k4), pivot


def gill_step(model, t, y, h, constants=None, memory_params=(MEMORY_RELAXATION, MEMORY_RAMP)):
    """One Runge-Kutta-Gill step (Gill 1951, as in seed 000); returns (y_next, diagnostics)."""
    k1, pivot = _rhs(model, t, y, constants, memory_params)
    k2, _ = _rhs(model, t + h / 2, y + (h / 2) * k1, constants, memory_params)
    k3, _ = _rhs(model, t + h / 2, y + h * ((-0.5 + _S2) * k1 + (1 - _S2) * k2), constants, memory_params)
    k4, _ = _rhs(model, t + h, y + h * (-_S2 * k2 + (1 + _S2) * k3), constants, memory_params)
    return y + (h / 6) * (k1 + (2 - 2 * _S2) * k2 + (2 + 2 * _S2) * k3 + k4), pivot


def project(model, q, qd, t, iterations=2):
    """Coordinate projection: least-norm corrections so that Phi(q, t) = 0 and Phi_q qd + Phi_t = 0."""
    shape = q.shape
    for _ in range(iterations):
        sys = constraint_system(model, q, qd, t)
        dq, _ = min_norm_correction(sys.jac, sys.phi)
        q = q - dq.reshape(shape)
    sys = constraint_system(model, q, qd, t)
    dqd, _ = min_norm_correction(sys.jac, sys.jac @ qd.reshape(-1) + sys.phi_t)
    return q, qd - dqd.reshape(shape)


def _fixed_step(model, y0, t0, dt, nsteps, save_every, step, do_project, checkpoint, unroll, max_violation, memory_params):
    nsaves = nsteps // save_every
    constants = mass_terms(model)
    nmemory = len(memory_indices(model))

    def advance(model, constants, t, y):
        y_new, pivot = step(model, t, y, dt, constants, memory_params)
        if do_project or nmemory:
            q, qd, work = unpack(y_new, nmemory)
            if do_project:
                q, qd = project(model, q, qd, t + dt)
            memory = None
            if nmemory:
                q_old, qd_old, _ = unpack(y, nmemory)
                memory = step_memory(model, q_old, qd_old, q, qd, memory_of(y, nmemory), dt)
            y_new = pack(q, qd, work, memory)
        return y_new, pivot

    if checkpoint:
        # Reverse mode keeps only each step's input state and recomputes the step's stages.
        advance = jax.checkpoint(advance)

    def one(carry, i):
        y, y_prev, status, t_fail, row = carry
        t = t0 + i * dt
        y_new, (pivot, pivot_row, violation, worst) = advance(model, constants, t, y)
        status, t_fail, row = first_failure(
            status, t_fail, row, RESULTS.singular_jacobian, pivot < SINGULAR_PIVOT, t, pivot_row
        )
        drifted = (status == RESULTS.successful) & (violation > max_violation)
        status, t_fail, row = first_failure(status, t_fail, row, RESULTS.constraint_violation, drifted, t, worst)
        status, t_fail, row = first_failure(status, t_fail, row, RESULTS.nonfinite, ~jnp.all(jnp.isfinite(y_new)), t + dt)
        # After a failure the state is held: at the last state within the violation bound when
        # the constraints drifted away, else at the state where the failure was detected.
        held = jnp.where(drifted, y_prev, y)
        ok = status == RESULTS.successful
        return (jnp.where(ok, y_new, held), jnp.where(ok, y, y_prev), status, t_fail, row), None

    def chunk(carry, c):
        if save_every == 1:
            carry, _ = one(carry, c)
        else:
            carry, _ = jax.lax.scan(one, carry, c * save_every + jnp.arange(save_every), unroll=min(unroll, save_every))
        return carry, carry[0]

    if checkpoint and save_every > 1:
        chunk = jax.checkpoint(chunk)
    carry0 = (y0, y0, jnp.asarray(RESULTS.successful), jnp.asarray(jnp.nan), jnp.asarray(-1))
    (_, _, status, t_fail, row), ys = jax.lax.scan(chunk, carry0, jnp.arange(nsaves), unroll=unroll if save_every == 1 else 1)
    return jnp.concatenate([y0[None], ys]), status, t_fail, row


def _diffrax(model, y0, t0, t1, ts, solver_name, rtol, atol, max_steps, dt, max_violation, memory_params):
    """Saved states (ns, ny) and (status, t_fail, fail_row) of a diffrax solve, checked at the
    saved times for a singular Jacobian and lost constraints, with states held after a failure
    as on the fixed-step path. A solver failure is dated at the first saved time not reached."""
    import diffrax
    import optimistix

    solver_class = getattr(diffrax, DIFFRAX_SOLVERS[solver_name])
    if issubclass(solver_class, diffrax.AbstractImplicitSolver):
        # Full Newton: the default chord iteration (one Jacobian per step) rejects most steps on
        # stiff springs, so the step size collapses.
        solver = solver_class(root_finder=optimistix.Newton(rtol=ROOT_TOLERANCE * rtol, atol=ROOT_TOLERANCE * atol))  # pyright: ignore[reportCallIssue]  # narrowed to the abstract class; every concrete implicit solver takes root_finder
    else:
        solver = solver_class()
    term = diffrax.ODETerm(lambda t, y, args: _rhs(model, t, y, memory_params=memory_params)[0])
    sol = diffrax.diffeqsolve(
        term,
        solver,
        t0,
        t1,
        dt,
        y0,
        saveat=diffrax.SaveAt(ts=ts),
        stepsize_controller=diffrax.PIDController(rtol=rtol, atol=atol),
        max_steps=max_steps,
        adjoint=diffrax.RecursiveCheckpointAdjoint(),
        throw=False,
    )
    ys = jnp.asarray(sol.ys)
    reached = jnp.all(jnp.isfinite(ys), axis=1)
    pivot, pivot_row, violation, worst = jax.vmap(lambda t, y: _rhs(model, t, y, memory_params=memory_params)[1])(ts, ys)
    solver_code = jnp.where(sol.result == diffrax.RESULTS.max_steps_reached, RESULTS.max_steps_reached, RESULTS.solver_failed)
    unreached = ~reached | ((sol.result != diffrax.RESULTS.successful) & (jnp.arange(ts.shape[0]) == ts.shape[0] - 1))
    # (code, flag per saved time, constraint row, index of the state to hold from the flagged one)
    checks = (
        (solver_code, unreached, jnp.full(ts.shape, -1), -1),
        (RESULTS.singular_jacobian, reached & (pivot < SINGULAR_PIVOT), pivot_row, 0),
        (RESULTS.constraint_violation, reached & (violation > max_violation), worst, -1),
    )
    ns = ts.shape[0]
    status, first, row, hold = jnp.asarray(RESULTS.successful), jnp.asarray(ns), jnp.asarray(-1), jnp.asarray(0)
    for code, flag, rows, back in checks:
        at = jnp.where(jnp.any(flag), jnp.argmax(flag), ns)
        earlier = at < first
        status, first = jnp.where(earlier, code, status), jnp.where(earlier, at, first)
        row, hold = jnp.where(earlier, rows[jnp.minimum(at, ns - 1)], row), jnp.where(earlier, back, hold)
    failed = status != RESULTS.successful
    last = jnp.maximum(first + hold, 0)
    index = jnp.arange(ns)
    ys = ys[jnp.where(failed & (index > last), last, index)]
    return ys, status, jnp.where(failed, ts[jnp.minimum(first, ns - 1)], jnp.nan), row


def energy_scale(energies):
    """Energy scale of a run (J) from `jaxmbd.energy`'s dict: the largest kinetic energy plus the
    ranges of the gravity and elastic energies."""
    return jnp.max(energies["kinetic"]) + jnp.ptp(energies["gravity"]) + jnp.ptp(energies["elastic"])


def check_energy(model: Model, solution: Solution, tolerance):
    """`solution` with the warning status `energy_drift` at the first saved time where the energy
    balance error |total - total[0] - work| exceeds `tolerance` times `energy_scale` (plus
    rounding: 64 eps of the largest |total| and |work|). Failed runs are left as they are."""
    e = energy(model, solution)
    scale = energy_scale(e)
    rounding = 64 * jnp.finfo(scale.dtype).eps * (jnp.max(jnp.abs(e["total"])) + jnp.max(jnp.abs(e["work"])))
    exceeded = jnp.abs(e["balance"]) > tolerance * scale + rounding
    status, t_fail, row = first_failure(
        solution.status, solution.t_fail, solution.fail_row, RESULTS.energy_drift, jnp.any(exceeded),
        solution.t[jnp.argmax(exceeded)],
    )
    return eqx.tree_at(lambda s: (s.status, s.t_fail, s.fail_row), solution, (status, t_fail, row))


def evaluate_dynamics(model: Model, ts, qs, qds, works, status, t_fail, fail_row, memory=None) -> Solution:
    """Accelerations, multipliers, reactions and violations at saved states (ns, nbody, 3);
    `memory` (ns, nmemory) m/s the contact memory, for models with LN or Flores contacts (a
    `ContactSolution` is then returned)."""

    def at(t, q, qd, m):
        mod = model if m is None else with_memory(model, m)
        acc = accelerations(mod, q, qd, t)
        return acc.qdd, acc.lam, instant_outputs(mod, acc.system, q, qd, t, acc.lam)

    qdd, lam, outputs = jax.vmap(at)(ts, qs, qds, memory)
    solution = make_solution(model, ts, qs, qds, qdd, lam, outputs, works, status, t_fail, fail_row)
    if memory is None:
        return solution
    fields = {f.name: getattr(solution, f.name) for f in dataclasses.fields(solution)}
    return ContactSolution(**fields, contact_memory=memory)


def simulate(
    model: Model,
    t1: float,
    dt: float,
    *,
    t0: float = 0.0,
    q0=None,
    qd0=None,
    integrator: str = "rk4",
    save_every: int = 1,
    project_steps: bool = False,
    checkpoint: bool = True,
    unroll: int = 1,
    rtol: float = 1e-8,
    atol: float = 1e-8,
    max_steps: int = 100_000,
    max_violation: float = 1e-3,
    energy_tolerance: float | None = ENERGY_TOLERANCE,
    throw: bool = True,
    memory_relaxation: float = MEMORY_RELAXATION,
    memory_ramp: float = MEMORY_RAMP,
) -> Solution:
    """Integrate the stabilised equations of motion from t0 to t1.

    **Arguments:**
    - `model`: the `Model`; its `alpha`, `beta` set the Baumgarte stabilisation.
    - `t1`, `dt`: end time and step (s), Python floats; (t1 - t0)/dt must be whole. For diffrax
      solvers `dt` is the first step and the save interval is `dt * save_every`.
    - `q0`, `qd0`: initial state (nbody, 3); default `model.q0`, `model.qd0` (assemble them first
      with `jaxmbd.assemble` when they only roughly satisfy the constraints).
    - `integrator`: "rk4", "gill" (Runge-Kutta-Gill), or a diffrax solver "tsit5", "dopri5",
      "dopri8" (adaptive), "kvaerno5" (stiff, implicit) with `rtol`, `atol`, `max_steps`.
    - `save_every`: save one state every this many steps (fixed-step integrators).
    - `project_steps`: project q and qd back onto the constraints after each fixed step.
    - `checkpoint`: recompute each save interval in the backward pass (`jax.checkpoint`), so
      reverse-mode memory grows with the number of saves, not of steps.
    - `unroll`: steps unrolled per loop iteration (speed only).
    - `max_violation`: the run fails (status `constraint_violation`) when max |Phi| (m or rad)
      exceeds this: the stabilisation lost the constraints, typically at a locking posture
      that a driver forces the mechanism through, or with too large a step. Adaptive solvers
      are checked at the saved times.
    - `energy_tolerance`: trust check. Where the energy balance error |E - E(t0) - W| exceeds
      this times the run's energy scale (largest kinetic energy + ranges of the gravity and
      elastic energies, J), the run gets the warning status `energy_drift` with
      the first such time: it finished, but its step or tolerances are too coarse for its
      fastest motion. None switches the check off.
    - `throw`: raise `SimulationError` on failure (time and constraint named) and warn
      (`SimulationWarning`) for a warning status; with False, read `Solution.status` (per element
      under `jax.vmap`).
    - `memory_relaxation`, `memory_ramp`: relaxation time (s) of the approach-velocity memory of
      LN and Flores contacts towards the penetration rate while open, and the depth (m) over which
      it freezes at impact (docs/contact.md).

    **Returns:** a `Solution` at t0, t0 + save_every dt, ..., t1. After a failure every later
    sample holds the last good state; a NaN or inf in any result is a failure (`nonfinite`) at
    the time of its sample.

    **Raises:** `ValueError` for bad times or options and `ModelError` for non-finite or
    non-physical model values or redundant constraints, before tracing; `SimulationError` (with
    `throw`) for a failure during the run.
    """
    if integrator not in INTEGRATORS:
        raise ValueError(f"simulate: unknown integrator {integrator!r}; choose one of {INTEGRATORS}")
    t0, t1, dt = float(t0), float(t1), float(dt)
    nsteps = check_time_grid(t0, t1, dt, "simulate", save_every=save_every)
    check_positive("simulate", rtol=rtol, atol=atol, max_steps=max_steps, unroll=unroll, max_violation=max_violation,
                   memory_relaxation=memory_relaxation, memory_ramp=memory_ramp)  # fmt: skip
    if energy_tolerance is not None:
        check_positive("simulate", energy_tolerance=energy_tolerance)
    check_history_size(model, nsteps // save_every + 1, "simulate", state_size=6 * model.nbody + 1)
    check_model_values(model, "simulate")
    q0 = model.q0 if q0 is None else jnp.asarray(q0, dtype=float)
    qd0 = model.qd0 if qd0 is None else jnp.asarray(qd0, dtype=float)
    check_constraint_rank(model, q0, t0, "simulate")
    options = dict(
        t0=t0, t1=t1, dt=dt, nsteps=nsteps, integrator=integrator, save_every=save_every,
        project_steps=project_steps, checkpoint=checkpoint, unroll=int(unroll), rtol=float(rtol), atol=float(atol),
        max_steps=int(max_steps), max_violation=float(max_violation),
        energy_tolerance=None if energy_tolerance is None else float(energy_tolerance),
        memory_params=(float(memory_relaxation), float(memory_ramp)),
    )
    return finish(_simulate(model, q0, qd0, **options), throw)


@functools.partial(jax.jit, static_argnames=(
    "t0", "t1", "dt", "nsteps", "integrator", "save_every", "project_steps", "checkpoint", "unroll", "rtol", "atol",
    "max_steps", "max_violation", "energy_tolerance", "memory_params",
))
def _simulate(
    model, q0, qd0, *, t0, t1, dt, nsteps, integrator, save_every, project_steps, checkpoint, unroll, rtol, atol,
    max_steps, max_violation, energy_tolerance=ENERGY_TOLERANCE, memory_params=(MEMORY_RELAXATION, MEMORY_RAMP),
):
    model = prepare(model)
    nmemory = len(memory_indices(model))
    y0 = pack(q0, qd0, jnp.zeros((), q0.dtype), initial_memory(model, q0, qd0) if nmemory else None)
    nsaves = nsteps // save_every
    ts = t0 + dt * save_every * jnp.arange(nsaves + 1)
    if integrator in FIXED_STEP:
        step = rk4_step if integrator == "rk4" else gill_step
        ys, status, t_fail, row = _fixed_step(
            model, y0, t0, dt, nsteps, save_every, step, project_steps, checkpoint, unroll, max_violation, memory_params
        )
    else:
        ys, status, t_fail, row = _diffrax(model, y0, t0, t1, ts, integrator, rtol, atol, max_steps, dt, max_violation, memory_params)
    memory = memory_of(ys, nmemory) if nmemory else None
    solution = evaluate_dynamics(model, ts, *unpack(ys, nmemory), status, t_fail, row, memory)
    return solution if energy_tolerance is None else check_energy(model, solution, energy_tolerance)
