"""jaxmbd.fitting.problems: the identification problems of the fitting toolkit, one module each,
named by what it fits:

- `residual_loads` (`fit_residuals`): segment masses, centres of mass and inertias of the 7-body
  gait model from the pelvis residual loads of inverse dynamics (equation error);
- `knee_swing` (`fit_swing`; data in `knee_swing_data`): the swing-phase knee's spring, damper
  and segment parameters by forward simulation against measured swings (output error); model
  classes with the passive knee moment (`passive_knee`), fits on several swings at once and
  leave-one-swing-out cross-validation in `knee_swing_models` (`fit_swings`, `leave_one_out`);
- `orthosis_geometry` (`fit_geometry`, `fit_spring`): the seed-002 knee orthosis's hinge
  fitted to the healthy knee's tibia path, then its spring to the knee loads;
- `foot_contact` (`fit_grf`; stances in `foot_contact_data`: `csu_stances`, `opensim_stances`):
  foot contact spheres on prescribed foot motion fitted to the measured ground reactions;
- `joint_gait` (`fit_joint`): the swing knee and the foot contacts with one parameter vector, on
  the knee angles and ground reactions of one stride.
"""

from . import foot_contact as foot_contact
from . import foot_contact_data as foot_contact_data
from . import joint_gait as joint_gait
from . import knee_swing as knee_swing
from . import knee_swing_data as knee_swing_data
from . import knee_swing_models as knee_swing_models
from . import orthosis_geometry as orthosis_geometry
from . import passive_knee as passive_knee
from . import residual_loads as residual_loads
from .foot_contact import fit_grf as fit_grf
from .joint_gait import fit_joint as fit_joint
from .knee_swing import fit_swing as fit_swing
from .knee_swing_models import fit_swings as fit_swings
from .knee_swing_models import leave_one_out as leave_one_out
from .orthosis_geometry import fit_geometry as fit_geometry
from .orthosis_geometry import fit_spring as fit_spring
from .residual_loads import fit_residuals as fit_residuals
