"""Robot models with CasADi kinematics and dynamics: a planar n-link arm, the Franka Panda, and any serial arm's URDF."""

from .arm import ChainModel, SerialArm
from .arm_description import ArmDescription, describe_chain
from .base import ModelFunction, RobotModel
from .panda import Panda
from .planar_arm import PlanarArm
from .robot_tree import RobotTree, URDFError
from .urdf import from_urdf

__all__ = ["RobotModel", "ModelFunction", "PlanarArm", "Panda", "ChainModel", "SerialArm", "ArmDescription",
           "RobotTree", "URDFError", "describe_chain", "from_urdf"]
