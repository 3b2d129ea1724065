"""What a sweep runs on each design: the analysis spec, the model it runs, and one design's solution.

`Analysis` is "kinematics" (fully driven models), "simulate" (forward dynamics) or
"inverse_dynamics" (the kinematics of the model with its drivers replaced by one angle driver
through a measured `Motion`). `solve_design` gives the `jaxmbd.Solution` of one design vector,
traceable under `jit`, `vmap` and `grad`.
"""

import dataclasses

import numpy as np

from jaxmbd import (
    AbstractFixedStep, Checks, ConfigurationError, ModelBuilder, ModelError, Spline, State, assemble, check_time_grid,
    kinematics, simulate, solver_named,
)

ANALYSES = ("kinematics", "simulate", "inverse_dynamics")
MOTION_DRIVER = "motion"  # the angle driver that "inverse_dynamics" puts in place of the model's drivers


@dataclasses.dataclass(frozen=True)
class Motion:
    """A measured motion: body `body`'s angle phi = offset + scale * value(t) (rad), through the
    samples `t` (s) and `value` by a cubic spline (e.g. knee flexion theta with scale -1 and
    offset -pi/2 for a tibia hanging from a fixed femur)."""

    body: str
    t: tuple
    value: tuple
    scale: float = 1.0
    offset: float = 0.0


@dataclasses.dataclass(frozen=True)
class Analysis:
    """What to run on each design: "kinematics" (zero-dof models), "simulate" (dynamics with
    `integrator` a name of `jaxmbd.SOLVERS`, "rk4" or "gill" for fixed steps, from `model.q0`,
    `qd0` assembled onto the design's constraints)
    or "inverse_dynamics" (the kinematics and multipliers of the model with its drivers replaced
    by `motion`: the driver "motion" then carries the moment the measured motion needs), on
    t0, t0 + dt, ..., t1 (s). `max_violation` (m or rad) fails a simulation that loses its
    constraints. Sweep checks (None: off): `min_margin` flags a design whose singularity margin
    falls below it (status 10), `max_jump` (m or rad) one whose body coordinates move more than
    that between consecutive samples (status 11, a jump of assembly branch)."""

    type: str = "kinematics"
    t1: float = 1.0
    dt: float = 0.01
    t0: float = 0.0
    integrator: str = "rk4"
    max_violation: float = 1e-3
    min_margin: float | None = None
    max_jump: float | None = None
    motion: Motion | None = None

    def __post_init__(self):
        if self.type not in ANALYSES:
            raise ConfigurationError(f"unknown analysis {self.type!r}; use one of {ANALYSES}")
        if (self.type == "inverse_dynamics") != (self.motion is not None):
            raise ConfigurationError('analysis "inverse_dynamics" needs a motion, and only it takes one')
        try:
            solver_named(self.integrator)
        except ValueError as error:
            raise ConfigurationError(f"analysis: {error}") from None


def analysis_model(model, analysis: Analysis):
    """The model an analysis runs: for "inverse_dynamics" its drivers replaced by one angle
    driver "motion" through the measured data (idempotent); else the model itself."""
    motion = analysis.motion
    if motion is None:
        return model
    if motion.body not in model.body_names:
        raise ModelError(f"motion body {motion.body!r} is not one of {list(model.body_names)}")
    values = motion.offset + motion.scale * np.asarray(motion.value, float)
    helper = ModelBuilder()
    for name in model.body_names:
        helper.body(name, 1.0, 1.0, (0.0, 0.0, 0.0))
    helper.angle_driver(motion.body, Spline(np.asarray(motion.t, float), values), name=MOTION_DRIVER)
    return model.replace(drivers=helper.build().drivers)


def solve_design(model, pset, analysis, z):
    """(the design's model, its `Solution`) for one design z (nvar,) of `pset` (traceable: jit,
    vmap, grad)."""
    t0, t1, dt = float(analysis.t0), float(analysis.t1), float(analysis.dt)
    m = pset.apply(None, z)
    if analysis.type == "simulate":
        q0, qd0, _ = assemble(m, t0)
        checks = Checks(max_violation=float(analysis.max_violation))
        sol = simulate(m, t1, dt, t0=t0, state0=State(q0, qd0), solver=_solver(analysis), checks=checks, throw=False)
    else:
        sol = kinematics(m, t1, dt, t0=t0, throw=False)
    return m, sol


def _solver(analysis):
    """The solver named by `analysis.integrator`, fixed-step ones without backward-pass
    checkpoints (a sweep runs forward; design optimisation keeps every step's stages)."""
    solver = solver_named(analysis.integrator)
    return dataclasses.replace(solver, checkpoint=False) if isinstance(solver, AbstractFixedStep) else solver


def check_grid(analysis):
    """The number of steps of the analysis' time grid. **Raises** `ModelError` on a bad grid."""
    return check_time_grid(float(analysis.t0), float(analysis.t1), float(analysis.dt), "kinematics", allow_empty=True)
