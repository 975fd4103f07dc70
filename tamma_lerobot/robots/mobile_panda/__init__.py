"""Franka Panda on a SLAMTEC Hermes base (``--robot.type=tamma_mobile_panda``), sim and real backends."""

from tamma_lerobot.robots.mobile_panda.backends import MobilePandaSetupError, NavigationGoalFailed
from tamma_lerobot.robots.mobile_panda.config_mobile_panda import TammaMobilePandaConfig
from tamma_lerobot.robots.mobile_panda.mobile_panda import MobilePandaFault, TammaMobilePanda

__all__ = ["MobilePandaFault", "MobilePandaSetupError", "NavigationGoalFailed", "TammaMobilePanda",
           "TammaMobilePandaConfig"]
