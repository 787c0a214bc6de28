"""Robot models with CasADi kinematics and dynamics: a planar n-link arm and the 7-joint Franka Panda."""

from .base import RobotModel
from .panda import Panda
from .planar_arm import PlanarArm

__all__ = ["RobotModel", "PlanarArm", "Panda"]
