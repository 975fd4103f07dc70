"""Where the Franka Panda description comes from: the ``example-robot-data`` wheel (Apache-2.0).

The wheel installs the URDF, SRDF and collision meshes under ``cmeel.prefix/share`` of the
environment; nothing is fetched at run time. The simulator, the arm planner and the robot all load
the arm from here, so they share one set of kinematic numbers.
"""

from __future__ import annotations

import functools
import site
import sys
from pathlib import Path

PANDA_REL = Path("cmeel.prefix/share/example-robot-data/robots/panda_description")
ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")
# the SRDF's "default" group state (MoveIt's ready pose)
READY_Q = (0.0, -0.785398, 0.0, -2.35619, 0.0, 1.5707, 0.785398)
# limits from panda.urdf (tests/test_mobile_panda.py checks them against the file)
ARM_Q_LOW = (-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973)
ARM_Q_HIGH = (2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973)
ARM_QD_MAX = (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61)


class PandaModelNotFound(FileNotFoundError):
    pass


def _candidates() -> list[Path]:
    roots = [*site.getsitepackages(), site.getusersitepackages(), *sys.path]
    return [Path(r) / PANDA_REL for r in roots if r]


@functools.cache
def panda_description_dir() -> Path:
    for d in _candidates():
        if (d / "urdf" / "panda.urdf").is_file():
            return d
    raise PandaModelNotFound(
        "the Franka Panda description was not found: install it with `pip install example-robot-data` "
        "(a dependency of tamma-lerobot; Apache-2.0, no download at run time)")


def panda_urdf() -> Path:
    return panda_description_dir() / "urdf" / "panda.urdf"


def panda_srdf() -> Path:
    return panda_description_dir() / "srdf" / "panda.srdf"


def package_dirs() -> list[str]:
    """For pinocchio's ``buildModelsFromUrdf(..., package_dirs)``: resolves ``package://example-robot-data/...``."""
    return [str(panda_description_dir().parents[2])]  # .../share


def resolve_mesh(uri: str) -> Path:
    """``package://example-robot-data/robots/...`` -> absolute path."""
    prefix = "package://"
    if uri.startswith(prefix):
        return panda_description_dir().parents[2] / uri[len(prefix):]
    return Path(uri)
