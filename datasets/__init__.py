"""jaxmbd.datasets: gait data access (installed as ``jaxmbd.datasets``; host-side NumPy only).

Readers (frozen records; values as documented per reader):
  read_storage(path) -> Storage            OpenSim .mot/.sto, raw values + header (inDegrees, ...)
  read_trc(path) -> MarkerTrajectory       .trc markers, metres, NaN for missing
  read_grf(path, external_loads=None) -> GroundReactions   GRF .mot force groups ("", "1", "l", "r")
  read_external_loads(xml) -> {body: ExternalLoad}          OpenSim ExternalLoads .xml
  read_csu(path) -> PlanarGaitTrial        Cleveland State planar rawdata.txt
  read_c3d(path) -> MarkerTrajectory       C3D via the optional ezc3d (pip install 'jaxmbd[c3d]')
  read_osim(path) -> OsimModel             OpenSim model, 2.x/3.x/4.x XML (bodies, joints, coordinates)
  read_inverse_dynamics_setup(xml)         OpenSim InverseDynamicsTool setup, paths resolved
  read_coordinates(storage, osim) -> TrialCoordinates   model coordinates in SI, one unit rule
  read_external_loads_file(xml) -> ExternalLoadsFile     every ExternalForce, datafile resolved
  write_storage(path, time, columns, data)  OpenSim .sto writer
Conventions (engine: SI, radians, knee flexion positive, x forward, y up):
  opensim_coordinates_to_engine, engine_coordinates_to_opensim,
  opensim_generalized_forces_to_engine, engine_generalized_forces_to_opensim,
  OPENSIM_KNEE_FLEXION_SIGN, knee_flexion_sign, sagittal, ENGINE_CONVENTION
Processing:
  lowpass, reflect_pad, butterworth3_zero_lag, opensim_coordinate_filter, natural_spline,
  winter_filtfilt, WINTER_CORRECTION,
  resample, time_grid, common_time_grid, gait_events (GaitEvents), strides,
  cut_strides, normalise_stride, normalise_strides, mask_cop
Registry:
  REGISTRY, DataSet, RemoteFile, get, fetch, verify, sha256, mirror_dir, default_cache_dir,
  embedded_path, load_default
Errors:
  DataFormatError (ValueError: file, line, field), ChecksumError (ValueError),
  DataWarning (UserWarning: a file read as OpenSim reads it, not as its header says)
"""

from ._records import AnalogData as AnalogData
from ._records import ExternalLoad as ExternalLoad
from ._records import ExternalLoadsFile as ExternalLoadsFile
from ._records import ForceGroup as ForceGroup
from ._records import GroundReactions as GroundReactions
from ._records import MarkerTrajectory as MarkerTrajectory
from ._records import PlanarGaitTrial as PlanarGaitTrial
from ._records import Storage as Storage
from .c3d import read_c3d as read_c3d
from .conventions import ENGINE_CONVENTION as ENGINE_CONVENTION
from .conventions import OPENSIM_KNEE_FLEXION_SIGN as OPENSIM_KNEE_FLEXION_SIGN
from .conventions import engine_coordinates_to_opensim as engine_coordinates_to_opensim
from .conventions import engine_generalized_forces_to_opensim as engine_generalized_forces_to_opensim
from .conventions import knee_flexion_sign as knee_flexion_sign
from .conventions import opensim_coordinates_to_engine as opensim_coordinates_to_engine
from .conventions import opensim_generalized_forces_to_engine as opensim_generalized_forces_to_engine
from .conventions import sagittal as sagittal
from .csu import read_csu as read_csu
from .errors import ChecksumError as ChecksumError
from .errors import DataFormatError as DataFormatError
from .errors import DataWarning as DataWarning
from .grf import read_external_loads as read_external_loads
from .grf import read_external_loads_file as read_external_loads_file
from .grf import read_grf as read_grf
from .opensim import read_storage as read_storage
from .opensim_coordinates import TrialCoordinates as TrialCoordinates
from .opensim_coordinates import read_coordinates as read_coordinates
from .opensim_setup import InverseDynamicsSetup as InverseDynamicsSetup
from .opensim_setup import read_inverse_dynamics_setup as read_inverse_dynamics_setup
from .osim import OsimModel as OsimModel
from .osim import read_osim as read_osim
from .opensim import write_storage as write_storage
from .processing import GaitEvents as GaitEvents
from .processing import common_time_grid as common_time_grid
from .processing import cut_strides as cut_strides
from .processing import gait_events as gait_events
from .processing import lowpass as lowpass
from .processing import butterworth3_zero_lag as butterworth3_zero_lag
from .processing import WINTER_CORRECTION as WINTER_CORRECTION
from .processing import winter_filtfilt as winter_filtfilt
from .processing import mask_cop as mask_cop
from .processing import natural_spline as natural_spline
from .processing import opensim_coordinate_filter as opensim_coordinate_filter
from .processing import reflect_pad as reflect_pad
from .processing import normalise_stride as normalise_stride
from .processing import normalise_strides as normalise_strides
from .processing import stride_knee_flexion as stride_knee_flexion
from .processing import resample as resample
from .processing import strides as strides
from .processing import time_grid as time_grid
from .registry import REGISTRY as REGISTRY
from .registry import DataSet as DataSet
from .registry import RemoteFile as RemoteFile
from .registry import default_cache_dir as default_cache_dir
from .registry import embedded_path as embedded_path
from .registry import fetch as fetch
from .registry import get as get
from .registry import load_default as load_default
from .registry import mirror_dir as mirror_dir
from .registry import sha256 as sha256
from .registry import verify as verify
from .trc import read_trc as read_trc
