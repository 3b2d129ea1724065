"""Model files: TOML reading and writing, and the model files shipped with jaxmbd."""

from .toml_model import dump_model as dump_model
from .toml_model import load_model as load_model
from .toml_model import loads_model as loads_model
from .toml_model import zoo_names as zoo_names
from .toml_model import zoo_path as zoo_path
from .osim import OsimModel as OsimModel
from .osim import read_osim as read_osim
from .osim import read_osim_bodies as read_osim_bodies
