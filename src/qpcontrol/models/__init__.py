"""Robot models with CasADi kinematics and dynamics."""

from .base import RobotModel
from .planar_arm import PlanarArm

__all__ = ["RobotModel", "PlanarArm"]
