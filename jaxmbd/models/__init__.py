"""Model zoo: parametric builders reused by tests, examples and benchmarks, and their TOML files."""

from .zoo import double_pendulum as double_pendulum
from .zoo import four_bar as four_bar
from .zoo import pendulum as pendulum
from .zoo import slider_crank as slider_crank
from .zoo import spring_pendulum as spring_pendulum
from .zoo import ZOO as ZOO
from .gait7 import gait7 as gait7
