"""Robots: ARX5 follower (``tamma_arx5_follower``), Franka Panda on a Hermes base (``tamma_mobile_panda``)."""

from tamma_lerobot.robots import arx5  # noqa: F401
from tamma_lerobot.robots import mobile_panda  # noqa: F401
