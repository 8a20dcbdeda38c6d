"""Robot and gripper models: the robot arm (:class:`RobotModel`, one folder per robot under
``robots/``), the TacUMI gripper (:class:`GripperModel`), inverse kinematics and collision.

Geometry the calibration needs (flange-to-TCP, flange-to-F/T-sensor, the payload distal of
the sensor) comes from the URDFs, not from constants in code.
"""

from ..wrench import Payload
from .gripper import GripperModel, JawGeometry, default_gripper, default_jaw
from .ik import IkOptions, IkSolver, IkTrajectory
from .model import TCP, JointLimits, RobotModel, RobotSpec, load_robot, robot_names
from .paths import robots_dir

DEFAULT_ROBOT = "panda"

__all__ = ["DEFAULT_ROBOT", "GripperModel", "IkOptions", "IkSolver", "IkTrajectory", "JawGeometry", "JointLimits",
           "Payload", "RobotModel", "RobotSpec", "TCP", "default_gripper", "default_jaw", "load_robot", "robot_names",
           "robots_dir"]
