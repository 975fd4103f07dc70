"""SlamwareClient against FakeSlamware (127.0.0.1 only): formats, motion, failures and retries."""

from __future__ import annotations

import math
import socket
import struct
import time

import numpy as np
import pytest
import requests

from tamma_lerobot.robots.mobile_panda.fake_slamware import FakeSlamware
from tamma_lerobot.robots.mobile_panda.slamware import (
    ACTIONS,
    CURRENT_ACTION,
    POSE,
    ROBOT_INFO,
    ExploreMap,
    SlamwareActionFailed,
    SlamwareClient,
    SlamwareConnectionError,
    SlamwareError,
    SlamwareHealthError,
    SlamwareHTTPError,
    SlamwareProtocolError,
    SlamwareTimeout,
    decode_explore_map,
    encode_explore_map,
)


@pytest.fixture
def fake():
    with FakeSlamware(linear_speed_mps=4.0, angular_speed_radps=8.0) as f:
        yield f


def client_for(fake: FakeSlamware, **kw) -> SlamwareClient:
    kw = {"timeout_s": 2.0, "retries": 2, "backoff_s": 0.01, **kw}
    return SlamwareClient("127.0.0.1", fake.port, **kw)


@pytest.fixture
def base(fake):
    with client_for(fake) as c:
        yield c


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class CountingSession(requests.Session):
    def __init__(self):
        super().__init__()
        self.calls: list[str] = []

    def request(self, method, url, *a, **kw):
        self.calls.append(method)
        return super().request(method, url, *a, **kw)


def angle_diff(a: float, b: float) -> float:
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


# ---- formats ----------------------------------------------------------------------------------


def test_fake_binds_loopback_only(fake):
    assert fake._httpd.server_address[0] == "127.0.0.1"
    assert fake.url == f"http://127.0.0.1:{fake.port}"


def test_pose_round_trip(base, fake):
    base.set_pose(1.5, -0.5, 0.3)
    sent = fake.last_body[("PUT", POSE)]
    assert sent == {"x": 1.5, "y": -0.5, "z": 0.0, "yaw": 0.3, "pitch": 0.0, "roll": 0.0}
    x, y, yaw = base.get_pose()
    assert (x, y, yaw) == pytest.approx((1.5, -0.5, 0.3))
    full = base.get_pose3d()
    assert set(full) == {"x", "y", "z", "yaw", "pitch", "roll"} and full["z"] == 0.0
    with pytest.raises(ValueError):
        base.set_pose(float("nan"), 0.0, 0.0)


def test_status_endpoints(base, fake):
    fake.quality = 73
    assert base.localization_quality() == 73
    assert base.power_status()["batteryPercentage"] == 80
    assert base.robot_info()["manufacturerName"] == "Slamtec"
    assert base.pois() == []
    h = base.health()
    assert h["hasError"] is False and h["baseError"] == []
    assert base.require_healthy() == h
    scan = base.laserscan()
    assert scan.distance_m.shape == scan.angle_rad.shape == scan.valid.shape == (360,)
    assert np.all(scan.distance_m == 2.0) and scan.pose == pytest.approx((0.0, 0.0, 0.0))
    assert base.current_action() is None


def test_health_errors_raise_naming_them(base, fake):
    fake.health_errors = [{"message": "motor brake released", "level": 2}]
    h = base.health()  # reports, does not raise
    assert h["hasError"] is True
    with pytest.raises(SlamwareHealthError, match="motor brake released") as e:
        base.require_healthy()
    assert e.value.errors[0]["message"] == "motor brake released"


def test_map_round_trip():
    rng = np.random.default_rng(0)
    grid = rng.integers(0, 256, size=(7, 11), dtype=np.uint8)  # not square: catches a transpose
    with FakeSlamware(grid=grid, map_origin_m=(-1.25, 2.5), map_resolution_m=0.05) as fake:
        with client_for(fake) as base:
            m = base.get_map()
    assert m.grid.dtype == np.uint8 and m.grid.shape == (7, 11) and (m.width, m.height) == (11, 7)
    np.testing.assert_array_equal(m.grid, grid)
    assert (m.origin_x_m, m.origin_y_m) == (-1.25, 2.5)
    assert m.resolution_m == pytest.approx(0.05, abs=1e-7)  # float32 on the wire
    np.testing.assert_array_equal(m.as_int8(), grid.view(np.int8))


def test_map_decode_follows_the_spec_table():
    # built from the spec's offsets by hand: origin, then size, resolution, 12 reserved, length, data
    header = struct.pack("<f", 0.5) + struct.pack("<f", -2.0) + struct.pack("<I", 3) + struct.pack("<I", 2)
    header += struct.pack("<f", 0.1) + b"\xff" * 12 + struct.pack("<I", 6)
    m = decode_explore_map(header + bytes([0, 1, 2, 3, 4, 5]))
    np.testing.assert_array_equal(m.grid, [[0, 1, 2], [3, 4, 5]])  # x fastest, first row at origin y
    assert (m.origin_x_m, m.origin_y_m) == (0.5, -2.0) and m.resolution_m == pytest.approx(0.1)
    assert encode_explore_map(m) == header.replace(b"\xff" * 12, bytes(12)) + bytes([0, 1, 2, 3, 4, 5])

    with pytest.raises(SlamwareProtocolError, match="truncated"):
        decode_explore_map(header + bytes(5))
    with pytest.raises(SlamwareProtocolError, match="expected 6"):
        decode_explore_map(header[:32] + struct.pack("<I", 7) + bytes(7))
    with pytest.raises(SlamwareProtocolError, match="shorter than"):
        decode_explore_map(header[:20])


def test_map_length_mismatch_from_server_raises(fake, base, monkeypatch):
    good = encode_explore_map(ExploreMap(np.zeros((4, 4), np.uint8), 0.0, 0.0, 0.05))
    monkeypatch.setattr(
        "tamma_lerobot.robots.mobile_panda.fake_slamware.encode_explore_map", lambda *a: good[:-3]
    )
    with pytest.raises(SlamwareProtocolError, match="maps/explore") as e:
        base.get_map()
    assert "\n" not in str(e.value)


# ---- motion -----------------------------------------------------------------------------------


def test_move_to_reaches_target(base, fake):
    fake.linear_speed_mps = 2.0  # ~0.7 s in all: time to see it running
    aid = base.move_to(1.0, 0.5, yaw=1.0)
    sent = fake.last_body[("POST", ACTIONS)]
    assert sent == {
        "action_name": "slamtec.agent.actions.MoveToAction",
        "options": {
            "target": {"x": 1.0, "y": 0.5, "z": 0.0},
            "move_options": {"mode": 0, "flags": ["precise", "with_yaw"], "yaw": 1.0},
        },
    }
    st = base.action_status(aid)
    assert st.action_id == aid and st.status in (0, 1) and not st.done
    assert base.current_action().action_id == aid
    done = base.wait_action(aid, timeout_s=5.0, poll_s=0.02)
    assert done.succeeded and done.result == 0 and done.action_name.endswith("MoveToAction")
    x, y, yaw = base.get_pose()
    assert math.hypot(x - 1.0, y - 0.5) < 1e-3 and angle_diff(yaw, 1.0) < 1e-3

    base.move_to(0.0, 0.0, precise=False)  # no yaw: no with_yaw flag, no yaw field
    assert fake.last_body[("POST", ACTIONS)]["options"]["move_options"] == {"mode": 0, "flags": []}


def test_rotate(base, fake):
    fake.set_pose(0.0, 0.0, 3.0)
    aid = base.rotate(math.pi / 2)
    assert fake.last_body[("POST", ACTIONS)] == {
        "action_name": "slamtec.agent.actions.RotateAction",
        "options": {"angle": math.pi / 2},
    }
    base.wait_action(aid, timeout_s=5.0, poll_s=0.02)
    assert angle_diff(base.get_pose()[2], 3.0 + math.pi / 2) < 1e-3  # wraps through +-pi


def test_move_by_and_go_home(base, fake):
    aid = base.move_by(0, 250)
    assert fake.last_body[("POST", ACTIONS)] == {
        "action_name": "slamtec.agent.actions.MoveByAction",
        "options": {"direction": 0, "duration": 250},
    }
    base.wait_action(aid, timeout_s=5.0, poll_s=0.02)
    assert base.get_pose() == pytest.approx((1.0, 0.0, 0.0), abs=1e-3)  # 4 m/s for 0.25 s
    base.wait_action(base.move_by(3, 100), timeout_s=5.0, poll_s=0.02)  # turn left 8 rad/s * 0.1 s
    assert base.get_pose()[2] == pytest.approx(0.8, abs=1e-3)
    for bad in ((4, 100), (0, 0), (0, 5000)):
        with pytest.raises(ValueError):
            base.move_by(*bad)

    aid = base.go_home()
    assert fake.last_body[("POST", ACTIONS)]["options"]["gohome_options"]["flags"] == "dock"
    base.wait_action(aid, timeout_s=5.0, poll_s=0.02)
    assert base.get_pose() == pytest.approx((0.0, 0.0, 0.0), abs=1e-3)
    assert base.power_status()["dockingStatus"] == "on_dock"


def test_cancel_stops_motion():
    with FakeSlamware(linear_speed_mps=1.0) as fake, client_for(fake) as base:
        aid = base.move_to(10.0, 0.0)
        time.sleep(0.15)
        base.cancel()
        assert fake.request_count("DELETE", CURRENT_ACTION) == 1
        x1 = base.get_pose()[0]
        time.sleep(0.15)
        x2 = base.get_pose()[0]
        assert 0.05 < x1 < 2.0 and x2 == x1
        st = base.action_status(aid)
        assert st.done and st.result == -2
        with pytest.raises(SlamwareActionFailed, match="aborted"):
            base.wait_action(aid, timeout_s=1.0)
        base.cancel()  # idle: harmless


def test_failed_action_raises_with_reason(base, fake):
    fake.fail_next_action = "path blocked by obstacle"
    aid = base.move_to(2.0, 0.0)
    with pytest.raises(SlamwareActionFailed) as e:
        base.wait_action(aid, timeout_s=5.0, poll_s=0.02)
    msg = str(e.value)
    assert "path blocked by obstacle" in msg and f"action {aid}" in msg
    assert "MoveToAction" in msg and "failed" in msg
    assert e.value.status.result == -1 and "\n" not in msg
    base.wait_action(base.move_to(0.5, 0.0), timeout_s=5.0, poll_s=0.02)  # the knob cleared itself


def test_new_action_aborts_the_running_one(base):
    first = base.move_to(20.0, 0.0)
    second = base.rotate(0.1)
    assert base.action_status(first).result == -2
    base.wait_action(second, timeout_s=5.0, poll_s=0.02)


def test_wait_action_timeout_cancels_the_action():
    with FakeSlamware(linear_speed_mps=0.5) as fake, client_for(fake) as base:
        aid = base.move_to(10.0, 0.0)
        t0 = time.monotonic()
        with pytest.raises(SlamwareTimeout, match="cancelled it") as e:
            base.wait_action(aid, timeout_s=0.3, poll_s=0.05)
        assert 0.25 < time.monotonic() - t0 < 2.0
        assert f"action {aid}" in str(e.value) and isinstance(e.value, SlamwareError)
        assert fake.request_count("DELETE", CURRENT_ACTION) == 1
        assert base.action_status(aid).result == -2


# ---- failures ---------------------------------------------------------------------------------


@pytest.mark.parametrize("code", [400, 503])
def test_refused_action_names_endpoint_and_is_not_retried(base, fake, code):
    fake.refuse_actions = code
    with pytest.raises(SlamwareHTTPError) as e:
        base.move_to(1.0, 0.0)
    msg = str(e.value)
    assert e.value.status_code == code and f"HTTP {code}" in msg
    assert f"POST {ACTIONS}" in msg and f"127.0.0.1:{fake.port}" in msg and "move_to" in msg and "Fix:" in msg
    assert "\n" not in msg and e.value.endpoint == ACTIONS
    assert fake.request_count("POST", ACTIONS) == 1


def test_get_5xx_is_retried(base, fake, monkeypatch):
    monkeypatch.setattr(fake, "handle", lambda *a: (503, "busy"))
    with pytest.raises(SlamwareHTTPError, match="after 3 attempts"):
        base.get_pose()
    assert fake.request_count("GET", POSE) == 3


def test_timeout_after_retries(fake):
    fake.delay_s = 1.0
    with client_for(fake, timeout_s=0.2, retries=2) as base:
        t0 = time.monotonic()
        with pytest.raises(SlamwareTimeout) as e:
            base.get_pose()
        assert time.monotonic() - t0 < 3.0  # 3 x 0.2 s, not 3 x delay_s
    msg = str(e.value)
    assert fake.request_count("GET", POSE) == 3  # the retries happened
    assert "after 3 attempts" in msg and f"GET {POSE}" in msg and f"127.0.0.1:{fake.port}" in msg
    assert "timeout_s" in msg and "\n" not in msg


def test_dropped_post_is_not_retried_but_get_is(base, fake):
    fake.drop_connection = True
    with pytest.raises(SlamwareConnectionError, match="not retried") as e:
        base.move_to(1.0, 0.0)
    assert fake.request_count("POST", ACTIONS) == 1  # the base may have received it: no second motion
    assert "closed the connection" in str(e.value)
    with pytest.raises(SlamwareConnectionError):
        base.get_pose()
    assert fake.request_count("GET", POSE) == 3


def test_connection_refused_names_address_and_fix():
    port = free_port()  # nothing listens there
    session = CountingSession()
    with SlamwareClient("127.0.0.1", port, timeout_s=0.5, retries=2, backoff_s=0.01, session=session) as base:
        with pytest.raises(SlamwareConnectionError) as e:
            base.get_pose()
        msg = str(e.value)
        assert f"127.0.0.1:{port}" in msg and "refused" in msg and "get_pose" in msg
        assert f"curl http://127.0.0.1:{port}{ROBOT_INFO}" in msg and "192.168.11.1" in msg
        assert "\n" not in msg
        with pytest.raises(SlamwareConnectionError):
            base.move_to(1.0, 0.0)
    # refused before sending: even the POST is retried
    assert session.calls == ["GET"] * 3 + ["POST"] * 3


def test_malformed_json(base, fake):
    fake.malformed_json = True
    with pytest.raises(SlamwareProtocolError) as e:
        base.get_pose()
    msg = str(e.value)
    assert f"GET {POSE}" in msg and "not JSON" in msg and f"127.0.0.1:{fake.port}" in msg and "\n" not in msg
    fake.malformed_json = False
    fake.handle = lambda *a: (200, {"nope": 1})  # JSON, but not an ActionInfo
    with pytest.raises(SlamwareProtocolError, match="action_id"):
        base.move_to(1.0, 0.0)


def test_unknown_action_id_is_a_404(base):
    with pytest.raises(SlamwareHTTPError) as e:
        base.action_status(9999)
    assert e.value.status_code == 404 and "last 20" in str(e.value)


def test_post_timeout_is_not_retried(fake):
    fake.delay_s = 1.0
    with client_for(fake, timeout_s=0.2, retries=2) as base:
        with pytest.raises(SlamwareTimeout, match="not retried") as e:
            base.rotate(1.0)
    assert fake.request_count("POST", ACTIONS) == 1 and "rotate" in str(e.value)
