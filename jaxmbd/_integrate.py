"""Forward dynamics: fixed-step RK4 and Runge-Kutta-Gill in a checkpointed `lax.scan`, or
diffrax's adaptive and stiff solvers over the stabilised index-1 ODE.

The integrated state is a `State`. Models with Lankarani-Nikravesh or Flores contacts carry one
memory per such contact in `State.memory`: the approach velocity, held while the contact is
closed (docs/contact.md). Fixed steps set it at each step's end (`step_memory`); diffrax solvers
integrate it (`memory_rate`). Models with bristle-friction contacts carry each one's deflection in
`State.deflection`: fixed steps evaluate it at each stage by the exact Dahl solution from the
step's start (`stage_deflection`) and set it at the step's end (`step_deflection`); diffrax
solvers integrate the Dahl law (`deflection_rate`).
"""

import dataclasses
import functools

import equinox as eqx
import jax
import jax.numpy as jnp

from ._checks import check_constraint_rank, check_history_size, check_model_values, check_time_grid
from ._compile import jit
from ._contact import (
    deflection_indices,
    deflection_rate,
    initial_deflection,
    initial_memory,
    memory_indices,
    memory_rate,
    stage_deflection,
    step_deflection,
    step_memory,
    with_contact_state,
    with_deflection,
    with_memory,
)
from ._diagnostics import energy
from ._dynamics import accelerations, mass_terms
from ._linalg import SINGULAR_PIVOT, min_norm_correction
from ._loops import blocked_scan
from ._model import Model
from ._options import Checks, ContactMemory
from ._reactions import instant_outputs, make_solution
from ._solution import RESULTS, Solution, finish, first_failure
from ._solvers import RK4, AbstractFixedStep, AbstractSolver, Adaptive
from ._state import State
from ._system import constraint_system


def _rhs(model, t, y: State, contact_memory: ContactMemory, constants=None, step_start=None):
    """dy/dt (a `State` of rates) and the step diagnostics (Schur pivot ratio, its row, max
    |Phi|, its row, and (qdd, lam) at (t, y)). `step_start` (s): for a stage of a fixed step
    from that time, where `y.deflection` is the step start's and held through the stages (rate
    0); None for an ODE."""
    if y.memory is not None:
        model = with_memory(model, y.memory)
    ddeflection = None
    if y.deflection is not None:
        if step_start is None:
            ddeflection = deflection_rate(model, y.q, y.qd, y.deflection, contact_memory.relaxation)
            model = with_deflection(model, y.deflection)
        else:
            ddeflection = jnp.zeros_like(y.deflection)
            model = with_deflection(model, stage_deflection(model, y.q, y.qd, y.deflection, t - step_start))
    acc = accelerations(model, y.q, y.qd, t, constants)
    violation = jnp.abs(acc.system.phi)
    worst = jnp.argmax(violation) if violation.size else jnp.asarray(-1)
    largest = jnp.max(violation, initial=0.0)
    dmemory = None
    if y.memory is not None:
        dmemory = memory_rate(model, y.q, y.qd, acc.qdd, y.memory, contact_memory.relaxation, contact_memory.ramp)
    return State(y.qd, acc.qdd, acc.power, dmemory, ddeflection), (acc.pivot, acc.pivot_row, largest, worst, (acc.qdd, acc.lam))


def _finite(y: State):
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(y)]))


def _select(flag, a: State, b: State) -> State:
    return jax.tree.map(lambda x, z: jnp.where(flag, x, z), a, b)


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


def _fixed_step(model, y0: State, t0, dt, nsteps, save_every, solver: AbstractFixedStep, max_violation, contact_memory):
    nsaves = nsteps // save_every
    constants = mass_terms(model)
    unroll = solver.unroll

    def advance(model, constants, t, y):
        rhs = lambda s, y_stage: _rhs(model, s, y_stage, contact_memory, constants, t)
        y_new, pivot = solver.step(rhs, t, y, dt)
        if solver.project:
            q, qd = project(model, y_new.q, y_new.qd, t + dt)
            y_new = dataclasses.replace(y_new, q=q, qd=qd)
        if y.deflection is not None:
            # z_max at both ends with the approach velocities of the step's start (as its stages).
            held = model if y.memory is None else with_memory(model, y.memory)
            deflection = step_deflection(held, y.q, y.qd, y_new.q, y_new.qd, y.deflection, dt)
            y_new = dataclasses.replace(y_new, deflection=deflection)
        if y.memory is not None:
            memory = step_memory(model, y.q, y.qd, y_new.q, y_new.qd, y.memory, dt)
            y_new = dataclasses.replace(y_new, memory=memory)
        return y_new, pivot

    if solver.checkpoint:
        # Reverse mode keeps only each step's input state and recomputes the step's stages.
        advance = jax.checkpoint(advance)

    def one(carry, i):
        y, y_prev, status, t_fail, row = carry
        t = t0 + i * dt
        y_new, (pivot, pivot_row, violation, worst, saved) = advance(model, constants, t, y)
        status, t_fail, row = first_failure(
            status, t_fail, row, RESULTS.singular_jacobian, pivot < SINGULAR_PIVOT, t, pivot_row
        )
        drifted = (status == RESULTS.successful) & (violation > max_violation)
        status, t_fail, row = first_failure(status, t_fail, row, RESULTS.constraint_violation, drifted, t, worst)
        status, t_fail, row = first_failure(status, t_fail, row, RESULTS.nonfinite, ~_finite(y_new), t + dt)
        # After a failure the state is held: at the last state within the violation bound when
        # the constraints drifted away, else at the state where the failure was detected.
        held = _select(drifted, y_prev, y)
        ok = status == RESULTS.successful
        return (_select(ok, y_new, held), _select(ok, y, y_prev), status, t_fail, row), saved

    def chunk(carry, c):
        if save_every == 1:  # the step's first stage is at the saved state: keep its qdd and lam
            carry, saved = one(carry, c)
        else:
            carry, _ = blocked_scan(lambda carry, i: (one(carry, i)[0], None), carry, c * save_every + jnp.arange(save_every),
                                    unroll=min(unroll, save_every))  # fmt: skip
            saved = None
        return carry, (carry[0], saved)

    if solver.checkpoint and save_every > 1:
        chunk = jax.checkpoint(chunk)
    carry0 = (y0, y0, jnp.asarray(RESULTS.successful), jnp.asarray(jnp.nan), jnp.asarray(-1))
    (_, _, status, t_fail, row), (ys, saved) = blocked_scan(chunk, carry0, jnp.arange(nsaves), unroll=unroll if save_every == 1 else 1)
    ys = jax.tree.map(lambda a, b: jnp.concatenate([a[None], b]), y0, ys)
    if saved is not None:  # the last saved state starts no step: its accelerations are solved here
        last = jax.tree.map(lambda y: y[-1], ys)
        final = _rhs(model, t0 + nsteps * dt, last, contact_memory, constants)[1][4]
        saved = jax.tree.map(lambda a, b: jnp.concatenate([a, b[None]]), saved, final)
    return ys, saved, status, t_fail, row


def _diffrax(model, y0: State, t0, t1, ts, solver: Adaptive, dt, max_violation, contact_memory):
    """Saved states (a `State` of (ns, ...)), their (qdd, lam) and (status, t_fail, fail_row) of a
    diffrax solve, checked at the saved times for a singular Jacobian and lost constraints, with
    states held after a failure as on the fixed-step path. A solver failure is dated at the first
    saved time not reached."""
    import diffrax  # here, not at the top: importing jaxmbd need not import diffrax

    term = diffrax.ODETerm(lambda t, y, args: _rhs(model, t, y, contact_memory)[0])
    sol = diffrax.diffeqsolve(
        term,
        solver.diffrax_solver(),
        t0,
        t1,
        dt,
        y0,
        saveat=diffrax.SaveAt(ts=ts),
        stepsize_controller=diffrax.PIDController(rtol=solver.rtol, atol=solver.atol),
        max_steps=solver.max_steps,
        adjoint=diffrax.RecursiveCheckpointAdjoint(),
        throw=False,
    )
    ys = sol.ys
    if ys is None:  # SaveAt(ts=ts) always saves
        raise RuntimeError("simulate: diffrax returned no saved states")
    reached = jax.vmap(_finite)(ys)
    diagnostics = jax.vmap(lambda t, y: _rhs(model, t, y, contact_memory)[1])
    pivot, pivot_row, violation, worst, saved = diagnostics(ts, ys)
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
    held = failed & (index > last)
    ys = jax.tree.map(lambda y: y[jnp.where(held, last, index)], ys)
    # A held state's accelerations are solved again at its own saved time (as the fixed steps do).
    saved = jax.lax.cond(jnp.any(held), lambda: diagnostics(ts, ys)[4], lambda: saved)
    return ys, saved, status, jnp.where(failed, ts[jnp.minimum(first, ns - 1)], jnp.nan), row


def _extremes(energies):
    """(largest kinetic energy, ranges of the gravity and elastic energies, largest |total| and
    |work|) in J, by one max-reduction over the run (a range as max x + max -x, equal to max - min)."""
    e = energies
    peaks = jnp.max(jnp.stack([e["kinetic"], e["gravity"], -e["gravity"], e["elastic"], -e["elastic"], jnp.abs(e["total"]),
                               jnp.abs(e["work"])]), axis=1)  # fmt: skip
    return peaks[0], peaks[1] + peaks[2], peaks[3] + peaks[4], peaks[5], peaks[6]


def energy_scale(energies):
    """Energy scale of a run (J) from `jaxmbd.energy`'s dict: the largest kinetic energy plus the
    ranges of the gravity and elastic energies."""
    kinetic, gravity, elastic, _, _ = _extremes(energies)
    return kinetic + gravity + elastic


def check_energy(model: Model, solution: Solution, tolerance):
    """`solution` with the warning status `energy_drift` at the first saved time where the energy
    balance error |total - total[0] - work| exceeds `tolerance` times `energy_scale` (plus
    rounding: 64 eps of the largest |total| and |work|). Failed runs are left as they are."""
    e = energy(model, solution)
    kinetic, gravity, elastic, total, work = _extremes(e)
    scale = kinetic + gravity + elastic
    rounding = 64 * jnp.finfo(scale.dtype).eps * (total + work)
    exceeded = jnp.abs(e["balance"]) > tolerance * scale + rounding
    first = jnp.argmax(exceeded)
    status, t_fail, row = first_failure(
        solution.status, solution.t_fail, solution.fail_row, RESULTS.energy_drift, exceeded[first], solution.t[first]
    )
    return eqx.tree_at(lambda s: (s.status, s.t_fail, s.fail_row), solution, (status, t_fail, row))


def _saved(model: Model, t, q, qd, memory=None, deflection=None, accelerations_multipliers=None):
    """(qdd (nbody, 3), lam (m,), `instant_outputs`) at time t (s) and state q, qd (nbody, 3),
    with the contact memory (nmemory,) and bristle deflections (ndeflection,) of the state (None
    for a model without them); `accelerations_multipliers` (qdd, lam) when already computed."""
    model = with_contact_state(model, memory, deflection)
    if accelerations_multipliers is None:
        acc = accelerations(model, q, qd, t)
        qdd, lam, system = acc.qdd, acc.lam, acc.system
    else:
        (qdd, lam), system = accelerations_multipliers, constraint_system(model, q, qd, t)
    return qdd, lam, instant_outputs(model, system, q, qd, t, lam)


def evaluate_dynamics(model: Model, ts, qs, qds, works, status, t_fail, fail_row, memory=None, deflection=None,
                      accelerations_multipliers=None) -> Solution:  # fmt: skip
    """Accelerations, multipliers, reactions and violations at saved states (ns, nbody, 3);
    `memory` (ns, nmemory) m/s the contact memory, for models with LN or Flores contacts
    (`Solution.contact_memory`), `deflection` (ns, ndeflection) m that of bristle contacts
    (`Solution.contact_deflection`). `accelerations_multipliers`: (qdd (ns, nbody, 3), lam
    (ns, m)) at the saved states where already solved (by the integrator), else None."""
    outputs_at = jax.vmap(functools.partial(_saved, model))
    qdd, lam, outputs = outputs_at(ts, qs, qds, memory, deflection, accelerations_multipliers)
    solution = make_solution(model, ts, qs, qds, qdd, lam, outputs, works, status, t_fail, fail_row)
    return dataclasses.replace(solution, contact_memory=memory, contact_deflection=deflection)


def simulate(
    model: Model,
    t1: float,
    dt: float,
    *,
    t0: float = 0.0,
    state0: State | None = None,
    solver: AbstractSolver = RK4(),
    save_every: int = 1,
    checks: Checks = Checks(),
    contact_memory: ContactMemory = ContactMemory(),
    throw: bool = True,
) -> Solution:
    """Integrate the stabilised equations of motion from t0 to t1.

    **Arguments:**
    - `model`: the `Model`; its `alpha`, `beta` set the Baumgarte stabilisation.
    - `t1`, `dt`: end time and step (s), Python floats; (t1 - t0)/dt must be whole. For an
      `Adaptive` solver `dt` is the first step and the save interval is `dt * save_every`.
    - `state0`: the initial `State`; default `State(model.q0, model.qd0)` (assemble them first
      with `jaxmbd.assemble` when they only roughly satisfy the constraints).
    - `solver`: `RK4()` (default), `Gill()` (Runge-Kutta-Gill), with their loop options
      (`project`, `checkpoint`, `unroll`), or `Adaptive(diffrax solver, rtol, atol, max_steps)`;
      `SOLVERS` holds them by name.
    - `save_every`: save one state every this many steps of `dt`.
    - `checks`: `Checks(max_violation, energy_tolerance)`, when the run fails (lost constraints)
      or gets the warning status `energy_drift`.
    - `contact_memory`: `ContactMemory(relaxation, ramp)` of LN and Flores contacts.
    - `throw`: raise `SimulationError` on failure (time and constraint named) and warn
      (`SimulationWarning`) for a warning status; with False, read `Solution.status` (per element
      under `jax.vmap`).

    Traceable: callable inside your own `jax.jit`, `jax.vmap` or `jax.grad` over model values
    and `state0`, with `throw=False` (or `throw=True`, which then stops the computation through
    `equinox.error_if`). The checks of values (finite, physical, full-rank constraints) run on
    concrete values only and are skipped for traced ones; those of times, options and structure
    always run, before tracing.

    **Returns:** a `Solution` at t0, t0 + save_every dt, ..., t1 (its `state` and `final_state`
    give the integrated `State`). After a failure every later sample holds the last good state;
    a NaN or inf in any result is a failure (`nonfinite`) at the time of its sample.

    **Raises:** `ValueError` for bad times or options and `ModelError` for non-finite or
    non-physical model values or redundant constraints, before tracing; `SimulationError` (with
    `throw`) for a failure during the run.
    """
    if not isinstance(solver, AbstractSolver):
        raise ValueError(f"simulate: solver must be a jaxmbd solver such as jaxmbd.RK4() or one of jaxmbd.SOLVERS, got {solver!r}")
    for name, value, kind in (("checks", checks, Checks), ("contact_memory", contact_memory, ContactMemory)):
        if not isinstance(value, kind):
            raise ValueError(f"simulate: {name} must be a jaxmbd.{kind.__name__}, got {value!r}")
    t0, t1, dt = float(t0), float(t1), float(dt)
    nsteps = check_time_grid(t0, t1, dt, "simulate", save_every=save_every)
    check_history_size(model, nsteps // save_every + 1, "simulate", state_size=6 * model.nbody + 1)
    check_model_values(model, "simulate")
    state0 = initial_state(model, state0)
    check_constraint_rank(model, state0.q, t0, "simulate")
    options = dict(t0=t0, t1=t1, dt=dt, nsteps=nsteps, solver=solver, save_every=save_every, checks=checks,
                   contact_memory=contact_memory)  # fmt: skip
    return finish(_simulate(model, state0, **options), throw)


def initial_state(model: Model, state0: State | None) -> State:
    """`state0` with float arrays (default `State(model.q0, model.qd0)`); `ValueError` unless
    its q and qd are (nbody, 3) and its memory and deflection, if given, (nmemory,) and
    (ndeflection,)."""
    if state0 is None:
        return State(model.q0, model.qd0, jnp.zeros((), model.q0.dtype))
    if not isinstance(state0, State):
        raise ValueError(f"simulate: state0 must be a jaxmbd.State, got {type(state0).__name__}")
    q, qd = jnp.asarray(state0.q, dtype=float), jnp.asarray(state0.qd, dtype=float)
    if q.shape != (model.nbody, 3):
        raise ValueError(f"simulate: state0.q must be (nbody, 3) = {(model.nbody, 3)} for this model, got {q.shape}")
    memory = _contact_state(state0.memory, len(memory_indices(model)), "memory", "LN and Flores contacts")
    deflection = _contact_state(state0.deflection, len(deflection_indices(model)), "deflection", "bristle-friction contacts")
    return State(q, qd, jnp.asarray(state0.work, dtype=float), memory, deflection)


def _contact_state(value, count, field, contacts):
    """`state0.<field>` as a float array (count,), or None when the field is None or the model
    has no such contacts (count 0); `ValueError` for another shape."""
    if value is None:
        return None
    value = jnp.asarray(value, dtype=float)
    if value.shape != (count,):
        raise ValueError(f"simulate: state0.{field} must be None or (n{field},) = ({count},) for this model's {contacts}, got {value.shape}")
    return value if count else None


@functools.partial(jit, static_argnames=("t0", "t1", "dt", "nsteps", "solver", "save_every", "checks", "contact_memory"))
def _simulate(model, state0, *, t0, t1, dt, nsteps, solver, save_every, checks, contact_memory):
    model = model.prepared()
    y0 = state0
    if memory_indices(model) and y0.memory is None:
        y0 = dataclasses.replace(y0, memory=initial_memory(model, y0.q, y0.qd))
    if deflection_indices(model) and y0.deflection is None:
        y0 = dataclasses.replace(y0, deflection=initial_deflection(model))
    nsaves = nsteps // save_every
    ts = t0 + dt * save_every * jnp.arange(nsaves + 1)
    if isinstance(solver, AbstractFixedStep):
        ys, saved, status, t_fail, row = _fixed_step(model, y0, t0, dt, nsteps, save_every, solver, checks.max_violation, contact_memory)
    else:
        ys, saved, status, t_fail, row = _diffrax(model, y0, t0, t1, ts, solver, dt, checks.max_violation, contact_memory)
    solution = evaluate_dynamics(model, ts, ys.q, ys.qd, ys.work, status, t_fail, row, ys.memory, ys.deflection, saved)
    return solution if checks.energy_tolerance is None else check_energy(model, solution, checks.energy_tolerance)
