"""tamma_lerobot: DP3 and TaMMa for LeRobot.

Importing the package registers its types with LeRobot's registries:
- policy ``dp3`` (``--policy.type=dp3``)
- env ``metaworld_pc`` (``--env.type=metaworld_pc``)
- faster frame loading for all-numeric LeRobot datasets (``tamma_lerobot.datasets.fast_loading``)
- processor steps ``tamma_depth_to_pointcloud``, ``tamma_workspace_crop``, ``tamma_farthest_point_sampling``
"""

__version__ = "0.1.0"

from tamma_lerobot import processors  # noqa: F401,E402
from tamma_lerobot.datasets import fast_loading as _fast_loading  # noqa: E402

_fast_loading.install()
from tamma_lerobot.envs import metaworld_pc  # noqa: F401,E402
from tamma_lerobot.policies import dp3  # noqa: F401,E402
