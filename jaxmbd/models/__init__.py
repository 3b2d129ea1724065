"""Model zoo: parametric builders reused by tests, examples and benchmarks, and their TOML files.

The standard mechanisms are functions of this package; the seed mechanisms are modules with
their geometry helpers: `knee_link` (seed 001), `slider_knee` (seed 000), `orthosis_knee`
(seed 002). `ZOO` maps each shipped file name to the builder whose defaults it holds.
"""

from . import knee_link as knee_link
from . import orthosis_knee as orthosis_knee
from . import slider_knee as slider_knee
from .zoo import double_pendulum as double_pendulum
from .zoo import four_bar as four_bar
from .zoo import pendulum as pendulum
from .zoo import slider_crank as slider_crank
from .zoo import spring_pendulum as spring_pendulum
from .zoo import STANDARD

ZOO = {
    **STANDARD,
    "knee-link": knee_link.knee_link,
    "knee-link-spring": knee_link.knee_link_spring,
    "slider-knee": slider_knee.slider_knee,
    "healthy-knee": orthosis_knee.healthy_knee,
    "orthosis-knee": orthosis_knee.orthosis_knee,
}
