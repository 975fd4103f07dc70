"""tamma_lerobot: DP3 and TaMMa for LeRobot.

Importing the package registers its types with LeRobot's registries (every LeRobot CLI imports it
at start-up through the ``lerobot_policy_tamma`` distribution):
- policies ``dp3`` and ``tamma`` (``--policy.type=...``)
- envs ``metaworld_pc``, ``tamma_arx5_desk`` and ``tamma_room`` (``--env.type=...``)
- robot ``tamma_arx5_follower``, teleoperator ``tamma_arx5_leader``
- cameras ``tamma_realsense`` and ``tamma_sim_rgbd``
- processor steps ``tamma_depth_to_pointcloud``, ``tamma_workspace_crop``,
  ``tamma_farthest_point_sampling``, ``tamma_depth_to_cloud``
- faster frame loading for all-numeric datasets (``tamma_lerobot.datasets.fast_loading``) and the
  recording sidecars of our devices (``tamma_lerobot.datasets.record_hooks``)
"""

__version__ = "0.1.0"

from tamma_lerobot import processors  # noqa: F401,E402
from tamma_lerobot.datasets import fast_loading as _fast_loading  # noqa: E402
from tamma_lerobot.datasets import record_hooks as _record_hooks  # noqa: E402

_fast_loading.install()
_record_hooks.install()
from tamma_lerobot import cameras, robots, teleoperators  # noqa: F401,E402
from tamma_lerobot.envs import arx5_desk, metaworld_pc, tamma_room  # noqa: F401,E402
from tamma_lerobot.policies import dp3, tamma  # noqa: F401,E402
