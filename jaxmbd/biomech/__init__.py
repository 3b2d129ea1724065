"""jaxmbd.biomech: the biomechanics layer between the engine and the fits.

OpenSim models of any XML generation become sagittal multibody models by their topology
(`SagittalModel`), and OpenSim trials get OpenSim's inverse dynamics on them
(`opensim_inverse_dynamics`, many trials of one model at once with
`opensim_inverse_dynamics_batch`), with guards against results no human motion gives.
"""

from .checks import PlausibilityError as PlausibilityError
from .opensim_id import AnalysisWarning as AnalysisWarning
from .opensim_id import InverseDynamicsResult as InverseDynamicsResult
from .opensim_id import opensim_inverse_dynamics as opensim_inverse_dynamics
from .opensim_id import opensim_inverse_dynamics_batch as opensim_inverse_dynamics_batch
from .opensim_kinematics import ModelKinematics as ModelKinematics
from .sagittal import PlanarBody as PlanarBody
from .sagittal import PlanarStates as PlanarStates
from .sagittal import SagittalModel as SagittalModel
