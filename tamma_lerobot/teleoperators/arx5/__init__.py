"""ARX5 leader arm (``--teleop.type=tamma_arx5_leader``): back-drivable real arm or scripted sim expert."""

from tamma_lerobot.teleoperators.arx5.arx5_leader import LeaderDisconnectedError, TammaArx5Leader
from tamma_lerobot.teleoperators.arx5.config_arx5_leader import TammaArx5LeaderConfig

__all__ = ["LeaderDisconnectedError", "TammaArx5Leader", "TammaArx5LeaderConfig"]
