"""Constraint families: one module per type, each evaluating a batch of constraints at once."""

from ._base import AbstractConstraint as AbstractConstraint
from ._base import AbstractDriver as AbstractDriver
from ._base import ConstraintTerms as ConstraintTerms
from .absolute import Absolute as Absolute
from .distance import Distance as Distance
from .drivers import AngleDriver as AngleDriver
from .drivers import CoordinateDriver as CoordinateDriver
from .drivers import DistanceDriver as DistanceDriver
from .drivers import PointOffsetDriver as PointOffsetDriver
from .drivers import RelativeAngleDriver as RelativeAngleDriver
from .drivers import RelativeCoordinateDriver as RelativeCoordinateDriver
from .relative_angle import RelativeAngle as RelativeAngle
from .revolute import Revolute as Revolute
from .rigid import Rigid as Rigid
from .translational import Translational as Translational
