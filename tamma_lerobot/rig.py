"""A process-local registry of the devices that work together in one LeRobot run (a "rig").

LeRobot's CLIs build the robot, its cameras and the teleoperator separately from their configs, so
devices that must share something find each other here by the rig name they were configured with
(``--robot.rig``, ``--teleop.rig``, a sim camera's ``rig``; default ``"default"``):

- the simulated ARX5 follower owns the MuJoCo desk; the sim camera renders it and the sim leader's
  scripted expert reads its state;
- the follower publishes its joint efforts, and a bilateral leader feeds them back (LeRobot 0.6.1's
  record and teleoperate loops call ``send_feedback`` only for the Unitree G1);
- connected depth cameras publish their intrinsics, depth scale and ``T_base_cam`` so that
  recordings carry them (``tamma_lerobot.datasets.record_hooks``).

Nothing here crosses a process boundary; DataLoader workers never need it.
"""

from __future__ import annotations

import threading
from collections import defaultdict
from collections.abc import Callable
from typing import Any

DEFAULT_RIG = "default"
_lock = threading.RLock()
_slots: dict[str, dict[str, Any]] = defaultdict(dict)
_episode_callbacks: dict[str, dict[str, Callable[[str], None]]] = defaultdict(dict)


class RigError(RuntimeError):
    pass


def publish(rig: str, key: str, value: Any) -> None:
    with _lock:
        _slots[rig][key] = value


def get(rig: str, key: str, default: Any = None) -> Any:
    with _lock:
        return _slots.get(rig, {}).get(key, default)


def get_any(key: str, default: Any = None) -> Any:
    """``key`` from whichever rig has it (the first one), e.g. "is any simulator running?"."""
    with _lock:
        for slot in _slots.values():
            if key in slot:
                return slot[key]
    return default


def require(rig: str, key: str, what: str, fix: str) -> Any:
    """The published value, or a one-line error naming what is missing and how to provide it."""
    with _lock:
        if key not in _slots.get(rig, {}):
            raise RigError(f"no {what} on rig {rig!r} in this process: {fix}")
        return _slots[rig][key]


def withdraw(rig: str, key: str, value: Any | None = None) -> None:
    """Remove ``key`` (only if it still holds ``value`` when one is given)."""
    with _lock:
        slot = _slots.get(rig)
        if slot is None or key not in slot:
            return
        if value is None or slot[key] is value:
            del slot[key]


def items(key_prefix: str) -> list[tuple[str, str, Any]]:
    """All (rig, key, value) whose key starts with ``key_prefix``."""
    with _lock:
        return [(r, k, v) for r, slot in _slots.items() for k, v in slot.items() if k.startswith(key_prefix)]


def on_episode_boundary(rig: str, name: str, callback: Callable[[str], None] | None) -> None:
    """Register (or with ``None`` remove) ``callback(event)``; events: ``"saved"``, ``"discarded"``."""
    with _lock:
        if callback is None:
            _episode_callbacks[rig].pop(name, None)
        else:
            _episode_callbacks[rig][name] = callback


def episode_boundary(event: str) -> None:
    with _lock:
        callbacks = [cb for per_rig in _episode_callbacks.values() for cb in per_rig.values()]
    for cb in callbacks:
        cb(event)


def clear() -> None:
    """Forget everything (tests)."""
    with _lock:
        _slots.clear()
        _episode_callbacks.clear()
