"""Subscene scanner for the mobile Panda (``--teleop.type=tamma_scanner``)."""

from tamma_lerobot.teleoperators.scanner.config_scanner import TammaScannerConfig
from tamma_lerobot.teleoperators.scanner.scanner import ScannerError, TammaScanner

__all__ = ["ScannerError", "TammaScanner", "TammaScannerConfig"]
