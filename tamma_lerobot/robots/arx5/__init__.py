"""ARX5 follower arm (``--robot.type=tamma_arx5_follower``), sim and real backends."""

from tamma_lerobot.robots.arx5.arx5_follower import Arx5FaultError, TammaArx5Follower
from tamma_lerobot.robots.arx5.backends import Arx5SetupError
from tamma_lerobot.robots.arx5.config_arx5_follower import TammaArx5FollowerConfig

__all__ = ["Arx5FaultError", "Arx5SetupError", "TammaArx5Follower", "TammaArx5FollowerConfig"]
