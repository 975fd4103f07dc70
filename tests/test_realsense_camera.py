"""tamma_realsense against a fake pyrealsense2: alignment, depth scale, intrinsics, missing SDK."""

import types

import numpy as np
import pytest

from lerobot.cameras.realsense import camera_realsense as lr_rs
from tamma_lerobot.cameras import realsense_d435 as ours
from tamma_lerobot.cameras.realsense_d435 import TammaRealSenseCamera, TammaRealSenseCameraConfig

H, W = 48, 64


def fake_rs(depth_scale):
    state = {"aligned": 0, "stopped": False}
    stream = types.SimpleNamespace(color="color", depth="depth")
    fmt = types.SimpleNamespace(rgb8="rgb8", z16="z16")

    class Intr:
        def __init__(self, fx, fy, ppx, ppy):
            self.fx, self.fy, self.ppx, self.ppy, self.width, self.height = fx, fy, ppx, ppy, W, H
            self.coeffs = [0.1, -0.2, 0.0, 0.0, 0.0]

    intrinsics = {"color": Intr(50.0, 51.0, 32.5, 24.5), "depth": Intr(40.0, 40.5, 31.0, 23.0)}

    class VideoProfile:
        def __init__(self, s):
            self.s = s

        def as_video_stream_profile(self):
            return self

        def fps(self):
            return 30

        def width(self):
            return W

        def height(self):
            return H

        def get_intrinsics(self):
            return intrinsics[self.s]

    class Device:
        def first_depth_sensor(self):
            return types.SimpleNamespace(get_depth_scale=lambda: depth_scale)

    class Profile:
        def get_stream(self, s):
            return VideoProfile(s)

        def get_device(self):
            return Device()

    class Frame:
        def __init__(self, data):
            self.data = data

        def get_data(self):
            return self.data

    class Frames:
        def __init__(self, aligned=False):
            self.aligned = aligned

        def get_color_frame(self):
            return Frame(np.full((H, W, 3), 7, np.uint8))

        def get_depth_frame(self):
            raw = np.full((H, W), 5000, np.uint16)  # 5000 units
            raw[0, 0] = 0
            return Frame(raw if self.aligned else raw[:, ::-1].copy())

    class Pipeline:
        def start(self, cfg):
            return Profile()

        def try_wait_for_frames(self, timeout_ms=0):
            return True, Frames()

        def stop(self):
            state["stopped"] = True

    class Align:
        def __init__(self, to):
            assert to == "color"

        def process(self, frames):
            state["aligned"] += 1
            return Frames(aligned=True)

    class Config:
        def enable_device(self, serial):
            pass

        def enable_stream(self, *a):
            pass

    Config.enable_device = staticmethod(lambda cfg, serial: None)
    return types.SimpleNamespace(stream=stream, format=fmt, pipeline=Pipeline, config=Config, align=Align), state


@pytest.fixture
def camera(monkeypatch, request):
    rs, state = fake_rs(request.param)
    monkeypatch.setattr(lr_rs, "rs", rs)
    monkeypatch.setattr(lr_rs, "require_package", lambda *a, **k: None)
    cam = TammaRealSenseCamera(TammaRealSenseCameraConfig(serial_number_or_name="123", width=W, height=H, fps=30,
                                                          warmup_s=1))
    cam.connect()
    yield cam, state
    if cam.is_connected:
        cam.disconnect()


@pytest.mark.parametrize("camera", [0.0001], indirect=True)
def test_aligned_depth_in_true_millimetres_and_colour_intrinsics(camera):
    cam, state = camera
    depth = cam.read_latest_depth()
    assert depth.shape == (H, W, 1) and depth.dtype == np.uint16
    assert depth[0, 0, 0] == 0  # no return stays "no return"
    assert depth[1, 1, 0] == 500  # 5000 raw units x 0.1 mm
    assert state["aligned"] > 0
    info = cam.camera_info()
    assert info["aligned_to_color"] and info["depth_scale_m"] == pytest.approx(0.0001)
    assert info["intrinsics"] == {"fx": 50.0, "fy": 51.0, "cx": 32.5, "cy": 24.5, "width": W, "height": H}
    assert info["distortion"][:2] == [0.1, -0.2]


@pytest.mark.parametrize("camera", [0.001], indirect=True)
def test_millimetre_sensor_untouched(camera):
    cam, _ = camera
    assert cam.read_latest_depth()[1, 1, 0] == 5000
    assert cam.read_latest().shape == (H, W, 3)


def test_missing_pyrealsense_names_the_extra(monkeypatch):
    monkeypatch.setattr(lr_rs, "rs", None)
    monkeypatch.setattr(ours.importlib.util, "find_spec", lambda name: None)
    with pytest.raises(ImportError, match=r"lerobot_policy_tamma\[realsense\]"):
        TammaRealSenseCamera(TammaRealSenseCameraConfig(serial_number_or_name="123", width=W, height=H, fps=30))
