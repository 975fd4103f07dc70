"""Where the hydra config tree lives, and the ``lerobot_default`` resolver it uses.

The tree is the repository's top-level ``configs/`` directory (``TAMMA_CONFIG_DIR`` overrides it;
hydra's ``--config-dir DIR`` adds a directory of your own configs in front of it).

``${lerobot_default:policy,dp3,num_inference_steps}`` is the default of a field of a registered
LeRobot config class (registries: ``policy``, ``env``, ``robot``, ``teleop``). Config files list the
fields one usually sweeps this way, so that ``policy.num_inference_steps=1,4,10`` works without
hydra's ``+`` and the value handed to LeRobot is exactly the dataclass default unless overridden:
nothing is copied that could drift from the code.
"""

from __future__ import annotations

import dataclasses
import enum
import os
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

CONFIG_DIR_ENV = "TAMMA_CONFIG_DIR"


def config_dir() -> Path:
    if os.environ.get(CONFIG_DIR_ENV):
        return Path(os.environ[CONFIG_DIR_ENV]).resolve()
    repo_configs = Path(__file__).resolve().parents[2] / "configs"
    if repo_configs.is_dir():
        return repo_configs
    cwd_configs = Path.cwd() / "configs"
    if cwd_configs.is_dir():
        return cwd_configs.resolve()
    raise FileNotFoundError(
        f"no hydra config tree: not found at {repo_configs} or {cwd_configs}; set {CONFIG_DIR_ENV}=DIR"
    )


def _registry(kind: str):
    from tamma_lerobot.experiments.bridge import register_plugins

    register_plugins()
    if kind == "policy":
        from lerobot.configs.policies import PreTrainedConfig

        return PreTrainedConfig
    if kind == "env":
        from lerobot.envs.configs import EnvConfig

        return EnvConfig
    if kind == "robot":
        from lerobot.robots import RobotConfig

        return RobotConfig
    if kind == "teleop":
        from lerobot.teleoperators import TeleoperatorConfig

        return TeleoperatorConfig
    raise ValueError(f"lerobot_default: unknown registry {kind!r}: use policy, env, robot or teleop")


def _plain(value: Any) -> Any:
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


def lerobot_default(kind: str, type_name: str, field_name: str) -> Any:
    cls = _registry(kind).get_choice_class(type_name)
    for f in dataclasses.fields(cls):
        if f.name == field_name:
            if f.default is not dataclasses.MISSING:
                return _plain(f.default)
            if f.default_factory is not dataclasses.MISSING:
                return _plain(f.default_factory())
            raise ValueError(f"lerobot_default: {cls.__name__}.{field_name} has no default")
    raise ValueError(f"lerobot_default: {cls.__name__} ({kind} {type_name!r}) has no field {field_name!r}")


def register_resolvers() -> None:
    if not OmegaConf.has_resolver("lerobot_default"):
        OmegaConf.register_new_resolver("lerobot_default", lerobot_default)


register_resolvers()
