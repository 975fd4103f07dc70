"""tamma-add-pointclouds' one-line errors, and that its step is the one the desk env uses."""

import json

import numpy as np
import pytest

from tamma_lerobot.datasets.add_pointclouds import AddPointCloudsError, build_step
from tamma_lerobot.datasets.record_hooks import read_camera_info
from tamma_lerobot.envs.arx5_desk import DESK_CROP_MAX, DESK_CROP_MIN

INFO = {"d435": {"intrinsics": {"fx": 60.0, "fy": 61.0, "cx": 31.5, "cy": 23.5, "width": 64, "height": 48},
                 "depth_unit": "mm", "T_base_cam": np.eye(4).tolist()}}


def test_missing_camera_file_names_the_fix(tmp_path):
    with pytest.raises(FileNotFoundError, match="--camera-info"):
        read_camera_info(tmp_path)


def test_camera_and_calibration_errors(tmp_path):
    (tmp_path / "meta").mkdir()
    (tmp_path / "meta" / "cameras.json").write_text(json.dumps(INFO))
    with pytest.raises(AddPointCloudsError, match=r"camera 'wrist' not in .*has \['d435'\]"):
        build_step(tmp_path, "wrist", 256, None, None)
    no_T = {"d435": {**INFO["d435"], "T_base_cam": None}}
    with pytest.raises(AddPointCloudsError, match="no T_base_cam: calibrate it"):
        build_step(tmp_path, "d435", 256, None, None, camera_info=no_T)
    step = build_step(tmp_path, "d435", 256, None, None)
    assert step.depth_key == "observation.images.d435_depth" and step.n_points == 256
    assert step.crop_min == list(DESK_CROP_MIN) and step.crop_max == list(DESK_CROP_MAX)
