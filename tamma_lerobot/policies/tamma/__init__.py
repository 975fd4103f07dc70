"""TaMMa, target-driven multi-subscene mobile manipulation: ``--policy.type=tamma``."""

from .configuration_tamma import TammaConfig
from .modeling_tamma import TammaPolicy
from .processor_tamma import make_tamma_pre_post_processors

__all__ = ["TammaConfig", "TammaPolicy", "make_tamma_pre_post_processors"]
