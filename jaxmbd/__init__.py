"""jaxmbd: differentiable planar multibody dynamics in JAX for biomechanics."""

import importlib.metadata

# Importing jaxmbd changes no global setting (JAX configuration, matplotlib backend) and starts
# no JAX computation: see use_synchronous_cpu_dispatch for the CPU dispatch workaround.
from . import models as models
from ._builder import ModelBuilder as ModelBuilder
from ._checks import check_constraint_rank as check_constraint_rank
from ._checks import check_fully_driven as check_fully_driven
from ._checks import check_time_grid as check_time_grid
from ._constraints import AbstractConstraint as AbstractConstraint
from ._constraints import AbstractDriver as AbstractDriver
from ._constraints import Absolute as Absolute
from ._constraints import AngleDriver as AngleDriver
from ._constraints import ConstraintTerms as ConstraintTerms
from ._constraints import CoordinateDriver as CoordinateDriver
from ._constraints import Distance as Distance
from ._constraints import DistanceDriver as DistanceDriver
from ._constraints import PointOffsetDriver as PointOffsetDriver
from ._constraints import RelativeAngle as RelativeAngle
from ._constraints import RelativeAngleDriver as RelativeAngleDriver
from ._constraints import RelativeCoordinateDriver as RelativeCoordinateDriver
from ._constraints import Revolute as Revolute
from ._constraints import Rigid as Rigid
from ._constraints import Translational as Translational
from ._contact import AbstractContact as AbstractContact
from ._contact import bristle_force as bristle_force
from ._contact import bristle_history as bristle_history
from ._contact import bristle_step as bristle_step
from ._contact import CircleContact as CircleContact
from ._contact import GroundContact as GroundContact
from ._contact import contact_forces as contact_forces
from ._contact import friction_force as friction_force
from ._contact import ground_reaction as ground_reaction
from ._contact import max_deflection as max_deflection
from ._contact import normal_force as normal_force
from ._diagnostics import energy as energy
from ._diagnostics import jacobian_singular_values as jacobian_singular_values
from ._diagnostics import max_constraint_violation as max_constraint_violation
from ._diagnostics import singularity as singularity
from ._diagnostics import smallest_singular_values as smallest_singular_values
from ._dynamics import accelerations as accelerations
from ._errors import ConfigurationError as ConfigurationError
from ._errors import ModelError as ModelError
from ._errors import SimulationError as SimulationError
from ._errors import SimulationWarning as SimulationWarning
from ._forces import AbstractForce as AbstractForce
from ._forces import AppliedLoad as AppliedLoad
from ._forces import GeneralizedForce as GeneralizedForce
from ._forces import RotationalSpringDamper as RotationalSpringDamper
from ._forces import SpringDamper as SpringDamper
from ._functions import AbstractFunction as AbstractFunction
from ._compile import compiler_options as compiler_options
from ._compile import jit as jit
from ._functions import Constant as Constant
from ._functions import Linear as Linear
from ._functions import PiecewiseLinear as PiecewiseLinear
from ._functions import Sine as Sine
from ._functions import Spline as Spline
from ._integrate import simulate as simulate
from ._inverse import inverse_dynamics as inverse_dynamics
from ._kinematics import assemble as assemble
from ._kinematics import kinematics as kinematics
from ._kinematics import solve_acceleration as solve_acceleration
from ._kinematics import solve_position as solve_position
from ._kinematics import solve_velocity as solve_velocity
from ._model import Model as Model
from ._options import Checks as Checks
from ._options import ContactMemory as ContactMemory
from ._runtime import use_synchronous_cpu_dispatch as use_synchronous_cpu_dispatch
from ._solvers import SOLVERS as SOLVERS
from ._solvers import RK4 as RK4
from ._solvers import AbstractFixedStep as AbstractFixedStep
from ._solvers import AbstractSolver as AbstractSolver
from ._solvers import Adaptive as Adaptive
from ._solvers import Gill as Gill
from ._solvers import solver_named as solver_named
from ._state import State as State
from .io import dump_model as dump_model
from .io import load_model as load_model
from .io import loads_model as loads_model
from ._solution import RESULTS as RESULTS
from ._solution import Solution as Solution
from ._validate import PHYSICAL_BOUNDS as PHYSICAL_BOUNDS
from ._validate import Bound as Bound
from ._system import constraint_system as constraint_system
from ._system import generalized_forces as generalized_forces

try:
    __version__ = importlib.metadata.version("jaxmbd")
except importlib.metadata.PackageNotFoundError:  # running from a source tree
    __version__ = "0.0.0"
