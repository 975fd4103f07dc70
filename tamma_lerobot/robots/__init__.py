"""Robots: ARX5 follower (``tamma_arx5_follower``)."""

from tamma_lerobot.robots import arx5  # noqa: F401
