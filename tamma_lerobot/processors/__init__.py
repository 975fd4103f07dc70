"""LeRobot processor steps of tamma_lerobot; importing this package registers them."""

from tamma_lerobot.processors.pointcloud_steps import (  # noqa: F401
    DepthToCloudStep,
    DepthToPointCloudStep,
    FarthestPointSamplingStep,
    WorkspaceCropStep,
)
