"""LeRobot plugin entry: LeRobot imports this module (named like our distribution) at CLI start-up.

Importing it registers every tamma_lerobot type (policies, envs, processor steps) with LeRobot.
"""

import tamma_lerobot  # noqa: F401  (registration happens at import)
