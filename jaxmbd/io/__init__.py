"""Model files: TOML reading and writing, and the model files shipped with jaxmbd."""

from .toml_model import dump_model as dump_model
from .toml_model import load_model as load_model
from .toml_model import loads_model as loads_model
from .toml_model import zoo_names as zoo_names
from .toml_model import zoo_path as zoo_path
