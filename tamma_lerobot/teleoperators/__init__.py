"""Teleoperators: ARX5 leader (``tamma_arx5_leader``), subscene scanner (``tamma_scanner``)."""

from tamma_lerobot.teleoperators import arx5  # noqa: F401
from tamma_lerobot.teleoperators import scanner  # noqa: F401
