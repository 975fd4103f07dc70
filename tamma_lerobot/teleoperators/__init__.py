"""Teleoperators: ARX5 leader (``tamma_arx5_leader``)."""

from tamma_lerobot.teleoperators import arx5  # noqa: F401
