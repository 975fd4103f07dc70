"""REST client for the SLAMTEC Hermes base (the Slamware REST agent on port 1448).

There is no Python SDK on PyPI; the base serves a REST API (firmware >= 4.0). ``SlamwareClient`` wraps
the part of it the mobile manipulator needs: localization, the explored occupancy map, system status
and the motion *actions* (MoveTo, MoveBy, Rotate, GoHome). There is no continuous velocity command
over REST: ``move_by`` is the closest (a short open-loop nudge without obstacle avoidance, to be re-sent
for continuous motion), everything else is a goal the base plans and drives to by itself.

Where the formats come from (public material, read in stored copies; none of it is ours):

- **The robot's own OpenAPI spec** (``http://<base>:1448/js/spec.js``, "Slamware RESTful API" 1.0.4,
  a copy of which is public): the endpoints; ``Pose3D`` ``{x, y, z, yaw, pitch, roll}`` (the spec
  spells it ``picth``; live bases and client code use ``pitch``, we read both); quality as a bare
  integer 0..100; ``PowerStatus``; ``DeviceInfo``; ``BaseHealthInfo`` ``{hasWarning, hasError,
  hasFatal, baseError: [{id, component, errorCode, level, message}]}``; ``LaserScan`` ``{pose,
  laser_points: [{distance, angle, valid}]}``; the action request ``{"action_name":
  "slamtec.agent.actions.<Name>", "options": {...}}`` with ``MoveToActionOptions`` ``{target: {x, y,
  z}, move_options: {mode, flags: ["precise", "with_yaw", ...], yaw, acceptable_precision,
  speed_ratio}}`` (a single ``target``; the ``targets`` list belongs to ``SeriesMoveToAction``),
  ``MoveByActionOptions`` ``{direction, duration}`` (``ActionDirection`` 0 forward, 1 backward,
  2 turn right, 3 turn left; duration in ms, default 500, "no obstacle avoidance, do not set it long"),
  ``RotateActionOptions`` ``{angle}`` (rad, positive counter-clockwise), ``GoHomeActionOptions``
  ``{gohome_options: {flags: "dock"|"no_dock", back_to_landing, charging_retry_count, move_options:
  {mode}}}``; the response ``ActionInfo`` ``{action_id, action_name, stage, state: {status, result,
  reason}}`` with ``status`` 0 NewBorn, 1 Working, 3 Paused, 4 Done and ``result`` 0 success,
  -1 failed, -2 aborted ("state.status 4 means the action ended, then read result");
  ``GET .../actions/{id}`` answers for the last 20 actions only (404 otherwise, or an
  ``ActionGravestone`` ``{action_id, state}``); cancel is ``DELETE .../actions/:current``; and the
  explore-map binary layout below.
- **Slamtec/HermesSampleApp** (the vendor's Android sample, ``model/RobotBean.kt``): the same
  ``PowerStatus`` fields.
- **Rengark/slamtec-emulator** (``models/Action.py``): the same ``ActionInfo``/``ActionState`` shape
  and result codes (it numbers Paused 2 where the spec says 3; we only ever test for 4).
- Public Python clients of the same API (one documents "taken directly from the robot's own live
  OpenAPI spec"): ``move_options`` flags built as ``["precise"]`` plus ``"with_yaw"`` only when a yaw
  is given, ``mode`` 0, the explore-map parse below, and the map cells being signed ``int8``
  (``Bitmap8Bit``; shown as ``uint8(128 + cell)``).

Explore map, ``GET /api/core/slam/v1/maps/explore`` -> ``application/octet-stream``, little-endian
(spec table; two independent public clients parse it the same way)::

    bytes 0-3    float32  origin x of the map (m, map frame)
    bytes 4-7    float32  origin y
    bytes 8-11   uint32   cells along x (width)
    bytes 12-15  uint32   cells along y (height)
    bytes 16-19  float32  resolution, cell edge (m)
    bytes 20-31           reserved
    bytes 32-35  uint32   number of data bytes that follow, "should equal width * height"
    bytes 36-    uint8[]  one byte per cell

What public code does not settle, and how this client copes:

- The spec's prose says "the first 32 bytes are metadata" and a public Go mock
  (aldhipradana/go-slamtecmock) writes a 32-byte header with width/height *first*; the spec's own
  table, and the clients that talked to real bases, put the origin first and the length at 32-35. We
  follow the table and check every length: a header whose ``data_len`` is not ``width * height`` or a
  body of the wrong size raises :class:`SlamwareProtocolError` instead of returning half a map.
- Cell order: row-major with x fastest and the first row at the origin's y (minimum y), as the
  clients that render it assume (they flip it vertically for display). ``ExploreMap.grid[iy, ix]``.
- Cell values: raw bytes; the clients read them as signed occupancy evidence (negative free,
  positive occupied, 0 unknown), see :meth:`ExploreMap.as_int8`. Nothing public states thresholds.
- The action id may come as an int or a numeric string; both are accepted. A missing ``reason`` is "".

HTTP failures all surface as :class:`SlamwareError` subclasses with one-line messages that name the
method, endpoint, ``host:port``, the cause and a fix. Retries (``retries`` extra attempts, exponential
backoff from ``backoff_s``): GET, PUT (set pose) and DELETE (cancel) are idempotent and are retried on
any transport failure and on 502/503/504; a POST (which starts a motion) is retried only when the
connection was refused or never established, i.e. when the base cannot have received it, so a lost
reply never makes the base move twice.
"""

from __future__ import annotations

import math
import struct
import time
from dataclasses import dataclass

import numpy as np
import requests
import urllib3.exceptions

DEFAULT_HOST = "192.168.11.1"
DEFAULT_PORT = 1448

POSE = "/api/core/slam/v1/localization/pose"
QUALITY = "/api/core/slam/v1/localization/quality"
EXPLORE_MAP = "/api/core/slam/v1/maps/explore"
POIS = "/api/core/artifact/v1/pois"
POWER_STATUS = "/api/core/system/v1/power/status"
ROBOT_INFO = "/api/core/system/v1/robot/info"
ROBOT_HEALTH = "/api/core/system/v1/robot/health"
LASERSCAN = "/api/core/system/v1/laserscan"
ACTIONS = "/api/core/motion/v1/actions"
CURRENT_ACTION = ACTIONS + "/:current"

ACTION_PREFIX = "slamtec.agent.actions."
MOVE_TO_ACTION = ACTION_PREFIX + "MoveToAction"
MOVE_BY_ACTION = ACTION_PREFIX + "MoveByAction"
ROTATE_ACTION = ACTION_PREFIX + "RotateAction"
GO_HOME_ACTION = ACTION_PREFIX + "GoHomeAction"

# ActionState codes (spec)
STATUS_NEWBORN, STATUS_WORKING, STATUS_PAUSED, STATUS_DONE = 0, 1, 3, 4
RESULT_SUCCESS, RESULT_FAILED, RESULT_ABORTED = 0, -1, -2
_RESULT_NAMES = {RESULT_SUCCESS: "succeeded", RESULT_FAILED: "failed", RESULT_ABORTED: "aborted"}

# ActionDirection (spec)
MOVE_FORWARD, MOVE_BACKWARD, TURN_RIGHT, TURN_LEFT = 0, 1, 2, 3
# MoveBy does not avoid obstacles and the spec warns against long durations; our own cap.
MAX_MOVE_BY_DURATION_MS = 1000

EXPLORE_HEADER_BYTES = 36
_IDEMPOTENT = frozenset({"GET", "PUT", "DELETE"})
_RETRYABLE_STATUS = frozenset({502, 503, 504})


# --------------------------------------------------------------------------------------------------
# errors


class SlamwareError(RuntimeError):
    """Any failure talking to the base. ``endpoint`` and ``address`` (``host:port``) say where."""

    def __init__(self, message: str, *, endpoint: str = "", address: str = ""):
        super().__init__(message)
        self.endpoint = endpoint
        self.address = address


class SlamwareConnectionError(SlamwareError):
    """Could not reach the base (refused, unreachable) or it dropped the connection unanswered."""


class SlamwareTimeout(SlamwareError, TimeoutError):
    """A request got no answer in ``timeout_s`` (after the retries), or an action outlived its wait."""


class SlamwareHTTPError(SlamwareError):
    """The base answered with a non-2xx status (``status_code``)."""

    def __init__(self, message: str, *, status_code: int, endpoint: str = "", address: str = ""):
        super().__init__(message, endpoint=endpoint, address=address)
        self.status_code = status_code


class SlamwareProtocolError(SlamwareError):
    """The base answered 2xx with something we cannot read (malformed JSON, wrong map length...)."""


class SlamwareActionFailed(SlamwareError):
    """A motion action ended with result -1 (failed) or -2 (aborted)."""

    def __init__(self, message: str, *, status: ActionStatus, endpoint: str = "", address: str = ""):
        super().__init__(message, endpoint=endpoint, address=address)
        self.status = status


class SlamwareHealthError(SlamwareError):
    """``require_healthy()``: the base reports errors or fatal faults (``errors`` lists them)."""

    def __init__(self, message: str, *, errors: list[dict], endpoint: str = "", address: str = ""):
        super().__init__(message, endpoint=endpoint, address=address)
        self.errors = errors


# --------------------------------------------------------------------------------------------------
# data


@dataclass(frozen=True)
class ExploreMap:
    """The explored occupancy grid. ``grid[iy, ix]`` (uint8, raw bytes) covers the cell whose lower
    corner is ``(origin_x_m + ix * resolution_m, origin_y_m + iy * resolution_m)`` in the map frame."""

    grid: np.ndarray
    origin_x_m: float
    origin_y_m: float
    resolution_m: float

    @property
    def width(self) -> int:
        return int(self.grid.shape[1])

    @property
    def height(self) -> int:
        return int(self.grid.shape[0])

    def as_int8(self) -> np.ndarray:
        """The cells as signed occupancy evidence (Slamware ``Bitmap8Bit``: <0 free, >0 occupied)."""
        return self.grid.view(np.int8)


@dataclass(frozen=True)
class ActionStatus:
    """One action's state. ``status`` 4 means it ended; then ``result`` 0 ok, -1 failed, -2 aborted."""

    action_id: int
    status: int
    result: int
    reason: str = ""
    action_name: str = ""
    stage: str = ""

    @property
    def done(self) -> bool:
        return self.status == STATUS_DONE

    @property
    def succeeded(self) -> bool:
        return self.done and self.result == RESULT_SUCCESS


@dataclass(frozen=True)
class LaserScan:
    """One lidar frame: ``angle_rad`` from the base's forward axis (counter-clockwise), ``pose`` the
    base pose (x, y, yaw) when the frame was observed."""

    pose: tuple[float, float, float]
    distance_m: np.ndarray
    angle_rad: np.ndarray
    valid: np.ndarray


def decode_explore_map(data: bytes) -> ExploreMap:
    """Parse the ``maps/explore`` body (layout in the module docstring); raises
    :class:`SlamwareProtocolError` on any length mismatch."""
    if len(data) < EXPLORE_HEADER_BYTES:
        raise SlamwareProtocolError(
            f"explore map body is {len(data)} bytes, shorter than its {EXPLORE_HEADER_BYTES}-byte header"
        )
    origin_x, origin_y, width, height, resolution = struct.unpack_from("<ffIIf", data, 0)
    (data_len,) = struct.unpack_from("<I", data, 32)
    if data_len != width * height:
        raise SlamwareProtocolError(
            f"explore map header says {data_len} data bytes for a {width}x{height} grid "
            f"(expected {width * height})"
        )
    if len(data) != EXPLORE_HEADER_BYTES + data_len:
        raise SlamwareProtocolError(
            f"explore map body is {len(data)} bytes, header promises {EXPLORE_HEADER_BYTES + data_len} "
            f"(a {width}x{height} grid): truncated or padded transfer"
        )
    if not (math.isfinite(resolution) and resolution > 0):
        raise SlamwareProtocolError(f"explore map resolution {resolution!r} is not a positive number")
    grid = np.frombuffer(data, dtype=np.uint8, count=data_len, offset=EXPLORE_HEADER_BYTES)
    return ExploreMap(grid.reshape(height, width).copy(), float(origin_x), float(origin_y), float(resolution))


def encode_explore_map(m: ExploreMap) -> bytes:
    """The inverse of :func:`decode_explore_map` (reserved bytes zero)."""
    grid = np.ascontiguousarray(m.grid, dtype=np.uint8)
    height, width = grid.shape
    header = struct.pack("<ffIIf12xI", m.origin_x_m, m.origin_y_m, width, height, m.resolution_m, grid.size)
    return header + grid.tobytes()


def _float(d: dict, *keys: str, default: float | None = None) -> float:
    for k in keys:
        v = d.get(k)
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            return float(v)
    if default is None:
        raise KeyError(keys[0])
    return default


def _one_line(text: str, limit: int = 160) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


# --------------------------------------------------------------------------------------------------
# client


class SlamwareClient:
    """Blocking REST client for one Hermes base. Thread-compatible (one ``requests.Session``), not
    thread-safe: give each thread its own client. Use as a context manager or call :meth:`close`.

    ``timeout_s`` bounds each HTTP attempt (connect and read); ``retries`` extra attempts follow with
    ``backoff_s * 2**k`` s between them (see the module docstring for which requests are retried).
    Pass ``session`` to share or instrument a ``requests.Session``; the client then leaves it open.
    """

    def __init__(
        self,
        host: str = DEFAULT_HOST,
        port: int = DEFAULT_PORT,
        timeout_s: float = 2.0,
        retries: int = 2,
        backoff_s: float = 0.2,
        session: requests.Session | None = None,
    ):
        if retries < 0:
            raise ValueError(f"retries must be >= 0, got {retries}")
        self.host = host
        self.port = int(port)
        self.timeout_s = float(timeout_s)
        self.retries = int(retries)
        self.backoff_s = float(backoff_s)
        self._own_session = session is None
        self._session = session if session is not None else requests.Session()

    @property
    def address(self) -> str:
        return f"{self.host}:{self.port}"

    @property
    def base_url(self) -> str:
        return f"http://{self.address}"

    def close(self) -> None:
        if self._own_session:
            self._session.close()

    def __enter__(self) -> SlamwareClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"SlamwareClient({self.host!r}, {self.port})"

    # ---- localization -------------------------------------------------------------------------

    def get_pose(self) -> tuple[float, float, float]:
        """The base pose in the map frame: (x_m, y_m, yaw_rad)."""
        p = self._pose3d("get_pose")
        return p["x"], p["y"], p["yaw"]

    def get_pose3d(self) -> dict[str, float]:
        """The full ``Pose3D``: x, y, z (m), yaw, pitch, roll (rad); missing z/pitch/roll read as 0."""
        return self._pose3d("get_pose3d")

    def _pose3d(self, method_name: str) -> dict[str, float]:
        body = self._json(method_name, "GET", POSE)
        try:
            return {
                "x": _float(body, "x"),
                "y": _float(body, "y"),
                "z": _float(body, "z", default=0.0),
                "yaw": _float(body, "yaw"),
                "pitch": _float(body, "pitch", "picth", default=0.0),
                "roll": _float(body, "roll", default=0.0),
            }
        except (KeyError, AttributeError):
            raise self._protocol_error(method_name, "GET", POSE, f"no numeric x/y/yaw in {body!r}") from None

    def set_pose(self, x: float, y: float, yaw: float) -> None:
        """Force the localization to (x_m, y_m, yaw_rad), e.g. after placing the base by hand."""
        pose = {"x": float(x), "y": float(y), "z": 0.0, "yaw": float(yaw), "pitch": 0.0, "roll": 0.0}
        if not all(math.isfinite(v) for v in pose.values()):
            raise ValueError(f"set_pose needs finite numbers, got x={x}, y={y}, yaw={yaw}")
        self._request("set_pose", "PUT", POSE, json=pose)

    def localization_quality(self) -> int:
        """Localization quality, 0 (lost) .. 100 (good)."""
        body = self._json("localization_quality", "GET", QUALITY)
        if isinstance(body, dict):  # tolerate a wrapped integer; the spec says a bare one
            body = next((body[k] for k in ("quality", "value", "result") if k in body), None)
        if isinstance(body, bool) or not isinstance(body, (int, float)) or not math.isfinite(body):
            raise self._protocol_error("localization_quality", "GET", QUALITY, f"not an integer: {body!r}")
        return int(body)

    # ---- map and artifacts --------------------------------------------------------------------

    def get_map(self) -> ExploreMap:
        """The whole explored occupancy grid (see :class:`ExploreMap`)."""
        r = self._request("get_map", "GET", EXPLORE_MAP, accept="application/octet-stream")
        try:
            return decode_explore_map(r.content)
        except SlamwareProtocolError as e:
            raise self._protocol_error("get_map", "GET", EXPLORE_MAP, str(e)) from None

    def pois(self) -> list[dict]:
        """Points of interest: ``[{id, pose: {x, y, yaw}, metadata: {display_name, ...}}]``."""
        body = self._json("pois", "GET", POIS)
        if not isinstance(body, list):
            raise self._protocol_error("pois", "GET", POIS, f"expected a JSON list, got {body!r}")
        return body

    # ---- system -------------------------------------------------------------------------------

    def power_status(self) -> dict:
        """``{batteryPercentage, dockingStatus, isCharging, isDCConnected, powerStage, sleepMode}``."""
        return self._json_dict("power_status", POWER_STATUS)

    def robot_info(self) -> dict:
        """``{manufacturerName, modelName, deviceID, hardwareVersion, softwareVersion, ...}``."""
        return self._json_dict("robot_info", ROBOT_INFO)

    def health(self) -> dict:
        """``{hasWarning, hasError, hasFatal, baseError: [...]}`` as reported; never raises on its
        content (see :meth:`require_healthy` for that)."""
        return self._json_dict("health", ROBOT_HEALTH)

    def require_healthy(self) -> dict:
        """:meth:`health`, raising :class:`SlamwareHealthError` when the base reports an error or a
        fatal fault (warnings pass). Call it before starting motion."""
        h = self.health()
        errors = [e for e in h.get("baseError") or [] if isinstance(e, dict)]
        if h.get("hasError") or h.get("hasFatal"):
            serious = [e for e in errors if int(e.get("level", 2)) >= 2] or errors
            listed = "; ".join(
                f"{e.get('message', '?')} (code {e.get('errorCode', '?')}, level {e.get('level', '?')})"
                for e in serious
            ) or "no details given"
            raise SlamwareHealthError(
                f"SlamwareClient.require_healthy(): GET {ROBOT_HEALTH} on {self.address} reports "
                f"{'fatal faults' if h.get('hasFatal') else 'errors'}: {_one_line(listed, 300)}. Fix: clear "
                "the cause on the base (e-stop, brake release, bumper...) and check again with health()",
                errors=serious,
                endpoint=ROBOT_HEALTH,
                address=self.address,
            )
        return h

    def laserscan(self) -> LaserScan:
        """The current lidar frame."""
        body = self._json_dict("laserscan", LASERSCAN)
        try:
            pose = body.get("pose") or {}
            pts = [p for p in body.get("laser_points") or [] if isinstance(p, dict)]
            return LaserScan(
                pose=(_float(pose, "x"), _float(pose, "y"), _float(pose, "yaw")),
                distance_m=np.array([_float(p, "distance") for p in pts], dtype=np.float64),
                angle_rad=np.array([_float(p, "angle") for p in pts], dtype=np.float64),
                valid=np.array([bool(p.get("valid", True)) for p in pts], dtype=bool),
            )
        except (KeyError, AttributeError):
            raise self._protocol_error("laserscan", "GET", LASERSCAN, f"unreadable frame {body!r}") from None

    # ---- motion -------------------------------------------------------------------------------

    def move_to(
        self,
        x: float,
        y: float,
        yaw: float | None = None,
        precise: bool = True,
        *,
        mode: int = 0,
        acceptable_precision_m: float | None = None,
        speed_ratio: float | None = None,
    ) -> int:
        """Start navigating to (x_m, y_m) in the map frame (ending at ``yaw`` rad when given) and return
        the action id. ``mode`` 0 free navigation, 1 strict track, 2 track first."""
        for name, v in (("x", x), ("y", y), ("yaw", 0.0 if yaw is None else yaw)):
            if not math.isfinite(v):
                raise ValueError(f"move_to: {name} must be finite, got {v}")
        flags = ["precise"] if precise else []
        move_options: dict = {"mode": int(mode), "flags": flags}
        if yaw is not None:
            flags.append("with_yaw")
            move_options["yaw"] = float(yaw)
        if acceptable_precision_m is not None:
            move_options["acceptable_precision"] = float(acceptable_precision_m)
        if speed_ratio is not None:
            move_options["speed_ratio"] = float(speed_ratio)
        options = {"target": {"x": float(x), "y": float(y), "z": 0.0}, "move_options": move_options}
        return self._start_action("move_to", MOVE_TO_ACTION, options)

    def move_by(self, direction: int, duration_ms: int = 500) -> int:
        """Open-loop nudge, no obstacle avoidance: ``direction`` 0 forward, 1 backward, 2 turn right,
        3 turn left, for ``duration_ms`` (1..``MAX_MOVE_BY_DURATION_MS``) at the base's configured
        speed. Re-send every ~100 ms for continuous motion. Returns the action id."""
        if direction not in (MOVE_FORWARD, MOVE_BACKWARD, TURN_RIGHT, TURN_LEFT):
            raise ValueError(
                f"move_by: direction must be 0 forward, 1 backward, 2 right, 3 left; got {direction}"
            )
        if not 0 < duration_ms <= MAX_MOVE_BY_DURATION_MS:
            raise ValueError(
                f"move_by: duration_ms must be in 1..{MAX_MOVE_BY_DURATION_MS} (MoveBy does not avoid "
                f"obstacles); got {duration_ms}"
            )
        options = {"direction": int(direction), "duration": int(duration_ms)}
        return self._start_action("move_by", MOVE_BY_ACTION, options)

    def rotate(self, angle_rad: float) -> int:
        """Turn in place by ``angle_rad`` (positive counter-clockwise). Returns the action id."""
        if not math.isfinite(angle_rad):
            raise ValueError(f"rotate: angle_rad must be finite, got {angle_rad}")
        return self._start_action("rotate", ROTATE_ACTION, {"angle": float(angle_rad)})

    def go_home(self, dock: bool = True) -> int:
        """Drive back to the charging dock (``dock=False``: to its landing point only)."""
        options = {
            "gohome_options": {
                "flags": "dock" if dock else "no_dock",
                "back_to_landing": True,
                "charging_retry_count": 3,
                "move_options": {"mode": 0},
            }
        }
        return self._start_action("go_home", GO_HOME_ACTION, options)

    def action_status(self, action_id: int) -> ActionStatus:
        path = f"{ACTIONS}/{int(action_id)}"
        return self._parse_action("action_status", "GET", path, self._json("action_status", "GET", path))

    def current_action(self) -> ActionStatus | None:
        """The running action, or None when the base is idle (404)."""
        try:
            body = self._json("current_action", "GET", CURRENT_ACTION)
        except SlamwareHTTPError as e:
            if e.status_code == 404:
                return None
            raise
        return self._parse_action("current_action", "GET", CURRENT_ACTION, body)

    def wait_action(self, action_id: int, timeout_s: float, poll_s: float = 0.1) -> ActionStatus:
        """Poll until the action ends. Returns its status on success; raises
        :class:`SlamwareActionFailed` if it failed or was aborted, and :class:`SlamwareTimeout` (after
        cancelling it, so the base does not keep driving unattended) if ``timeout_s`` passes first."""
        deadline = time.monotonic() + timeout_s
        while True:
            st = self.action_status(action_id)
            if st.done:
                if st.result == RESULT_SUCCESS:
                    return st
                what = _RESULT_NAMES.get(st.result, f"ended with result {st.result}")
                raise SlamwareActionFailed(
                    f"SlamwareClient.wait_action(): action {action_id} "
                    f"({st.action_name or 'unknown action'}) {what} on {self.address}: "
                    f"reason {st.reason or 'not given'!r}. Fix: check require_healthy(), "
                    "localization_quality() and that the target is reachable on the map, then retry",
                    status=st,
                    endpoint=f"{ACTIONS}/{action_id}",
                    address=self.address,
                )
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            time.sleep(min(poll_s, remaining))
        try:
            self.cancel()
            cancelled = "cancelled it"
        except SlamwareError as e:
            cancelled = f"cancelling it FAILED ({_one_line(e, 120)}), stop the base by hand"
        raise SlamwareTimeout(
            f"SlamwareClient.wait_action(): action {action_id} ({st.action_name or 'unknown action'}) still "
            f"running (status {st.status}, stage {st.stage or '?'}) after {timeout_s:g} s on {self.address}; "
            f"{cancelled}. Fix: allow a longer timeout_s for far targets, or check why the base is stuck",
            endpoint=f"{ACTIONS}/{action_id}",
            address=self.address,
        )

    def cancel(self) -> None:
        """Abort the current action (the base stops); harmless when idle."""
        self._request("cancel", "DELETE", CURRENT_ACTION)

    # ---- internals ----------------------------------------------------------------------------

    def _start_action(self, method_name: str, action_name: str, options: dict) -> int:
        body = self._json(method_name, "POST", ACTIONS, json={"action_name": action_name, "options": options})
        return self._parse_action(method_name, "POST", ACTIONS, body).action_id

    def _parse_action(self, method_name: str, http: str, path: str, body) -> ActionStatus:
        try:
            state = body.get("state") or {}
            action_id = body["action_id"]
            if isinstance(action_id, bool):
                raise TypeError
            return ActionStatus(
                action_id=int(action_id),
                status=int(state["status"]),
                result=int(state.get("result", RESULT_SUCCESS)),
                reason=str(state.get("reason") or ""),
                action_name=str(body.get("action_name") or ""),
                stage=str(body.get("stage") or ""),
            )
        except (KeyError, TypeError, ValueError, AttributeError):
            raise self._protocol_error(
                method_name, http, path, f"no action_id/state.status in {_one_line(repr(body))}"
            ) from None

    def _json_dict(self, method_name: str, path: str) -> dict:
        body = self._json(method_name, "GET", path)
        if not isinstance(body, dict):
            got = _one_line(repr(body))
            raise self._protocol_error(method_name, "GET", path, f"expected a JSON object, got {got}")
        return body

    def _json(self, method_name: str, http: str, path: str, json=None):
        r = self._request(method_name, http, path, json=json)
        try:
            return r.json()
        except ValueError:
            raise self._protocol_error(
                method_name, http, path, f"reply is not JSON: {_one_line(r.text, 80)!r}"
            ) from None

    def _where(self, method_name: str, http: str, path: str) -> str:
        return f"SlamwareClient.{method_name}(): {http} {path} on {self.address}"

    def _check_cmd(self) -> str:
        return f"check with `curl {self.base_url}{ROBOT_INFO}`"

    def _protocol_error(self, method_name: str, http: str, path: str, cause: str) -> SlamwareProtocolError:
        return SlamwareProtocolError(
            f"{self._where(method_name, http, path)}: unexpected reply, {_one_line(cause, 200)}. Fix: is "
            f"this a Slamware base (firmware >= 4.0) and nothing else listening on {self.address}? "
            f"{self._check_cmd()}",
            endpoint=path,
            address=self.address,
        )

    def _request(self, method_name: str, http: str, path: str, json=None, accept: str = "application/json"):
        """One logical request with retries; returns the 2xx ``requests.Response``."""
        url = self.base_url + path
        attempts = self.retries + 1
        last: Exception | None = None
        for attempt in range(attempts):
            if attempt:
                time.sleep(self.backoff_s * 2 ** (attempt - 1))
            try:
                r = self._session.request(
                    http, url, json=json, timeout=self.timeout_s, headers={"Accept": accept}
                )
            except requests.exceptions.RequestException as e:
                last = e
                never_sent = _never_sent(e)
                if http in _IDEMPOTENT or never_sent:
                    continue
                break  # a POST the base may have received: never repeat it
            if 200 <= r.status_code < 300:
                return r
            last = r
            if http in _IDEMPOTENT and r.status_code in _RETRYABLE_STATUS:
                continue
            break
        raise self._failure(method_name, http, path, last, attempt + 1)

    def _failure(self, method_name: str, http: str, path: str, last, tries: int) -> SlamwareError:
        where = self._where(method_name, http, path)
        after = f" after {tries} attempts" if tries > 1 else ""
        net_fix = (
            f"is the base on and this machine on its network (default {DEFAULT_HOST})? {self._check_cmd()}"
        )
        kw = dict(endpoint=path, address=self.address)
        if isinstance(last, requests.Response):
            code = last.status_code
            body = _one_line(last.text, 120) or "(empty body)"
            if code == 404:
                fix = (
                    "does this firmware have this endpoint (or does that action id still exist; the base "
                    f"keeps the last 20)? see robot_info() and {self.base_url}/js/spec.js"
                )
            elif 400 <= code < 500:
                fix = (
                    "the base refused the request: check its arguments, that localization_quality() is good "
                    "and that require_healthy() passes (no e-stop / brake release)"
                )
            else:
                fix = (
                    "the base reported an internal error: check require_healthy(), retry, "
                    "reboot the base if it persists"
                )
            msg = f"{where}: HTTP {code}{after}: {body!r}. Fix: {fix}"
            return SlamwareHTTPError(msg, status_code=code, **kw)
        if isinstance(last, requests.exceptions.Timeout):
            connecting = isinstance(last, requests.exceptions.ConnectTimeout)
            stage = "connecting" if connecting else "waiting for the reply"
            if not (connecting or http in _IDEMPOTENT):
                stage += " (not retried: the base may have received it, see current_action())"
            return SlamwareTimeout(
                f"{where}: timed out {stage} ({self.timeout_s:g} s per attempt){after}. Fix: {net_fix}; "
                f"if it answers slowly, raise timeout_s",
                **kw,
            )
        if isinstance(last, requests.exceptions.ConnectionError):
            if _never_sent(last):
                cause = f"connection refused or host unreachable{after}"
            else:
                cause = (
                    f"the base closed the connection without answering{after}"
                    + ("" if http in _IDEMPOTENT else " (not retried: the base may have received it)")
                )
            root = _one_line(_root(last), 100)
            return SlamwareConnectionError(f"{where}: {cause} ({root}). Fix: {net_fix}", **kw)
        return SlamwareError(f"{where}: {_one_line(repr(last), 160)}{after}. Fix: {net_fix}", **kw)


def _root(e: BaseException) -> str:
    """The innermost cause worth printing (urllib3 wraps it two or three levels deep)."""
    seen = e
    for _ in range(5):
        nxt = getattr(seen, "reason", None)
        if nxt is None and seen.args and isinstance(seen.args[0], BaseException):
            nxt = seen.args[0]
        if not isinstance(nxt, BaseException):
            break
        seen = nxt
    return f"{type(seen).__name__}: {seen}"


def _never_sent(e: BaseException) -> bool:
    """True when the request cannot have reached the server: the TCP connection never opened
    (refused, unreachable, DNS, connect timeout). A reset or an unanswered close after sending is not."""
    if isinstance(e, requests.exceptions.ConnectTimeout):
        return True
    seen: object = e
    for _ in range(5):
        if isinstance(seen, (urllib3.exceptions.NewConnectionError, urllib3.exceptions.ConnectTimeoutError)):
            return True
        if isinstance(seen, urllib3.exceptions.MaxRetryError):
            seen = seen.reason
        elif isinstance(seen, BaseException) and seen.args and isinstance(seen.args[0], BaseException):
            seen = seen.args[0]
        else:
            return False
    return False
