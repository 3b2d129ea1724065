"""jaxmbd.fitting.problems: the identification problems of the fitting toolkit, one module each,
named here by what they fit (the module names stay as they are):

- residual loads (`residual`, `fit_residuals`): segment masses, centres of mass and inertias of
  the 7-body gait model from the pelvis residual loads of inverse dynamics (equation error);
- knee swing (`swing`, `fit_swing`; data in `swing_data`): the swing-phase knee's spring, damper
  and segment parameters by forward simulation against measured swings (output error); model
  classes with the passive knee moment (`passive_knee`), fits on several swings at once and
  leave-one-swing-out cross-validation in `swing_models` (`fit_swings`, `leave_one_out`);
- orthosis geometry (`device`, `fit_geometry`, `fit_spring`): the seed-002 knee orthosis's hinge
  fitted to the healthy knee's tibia path, then its spring to the knee loads;
- foot contact (`grf`, `fit_grf`): foot contact spheres on prescribed foot motion fitted to the
  measured ground reactions.
"""

from . import device as device
from . import grf as grf
from . import residual as residual
from . import swing as swing
from . import swing_data as swing_data
from . import swing_models as swing_models
from . import passive_knee as passive_knee
from .device import fit_geometry as fit_geometry
from .device import fit_spring as fit_spring
from .grf import fit_grf as fit_grf
from .residual import fit_residuals as fit_residuals
from .swing import fit_swing as fit_swing
from .swing_models import fit_swings as fit_swings
from .swing_models import leave_one_out as leave_one_out
