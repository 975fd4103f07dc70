"""Running a task runner inside a LeRobot policy: the runner thinks in skills (drive there, grasp,
place) and calls ``robot.step()`` once per control period; LeRobot calls ``select_action(obs)``
once per control period. ``RobotLink`` joins the two.

The runner runs in its own thread against ``RobotProxy``, a ``skills.MobileManipulator``
(``set_arm_target``, ``set_gripper``, ``set_base_velocity``, ``step``, ``arm_q``, ``gripper_width``,
``base_pose``, ``T_map_tcp``, ``time_s``...) built only from the robot's observation: joints,
gripper, base pose. ``step()`` hands the pending command to
``select_action`` and blocks until the next observation arrives. Time stands still while the runner
plans (the simulator waits for the action), as it would with a real robot holding still.

The proxy cannot sense contacts or whether objects have settled: ``arm_contacts()`` is empty and
``is_stable()`` means "the arm has stopped".
"""

from __future__ import annotations

import queue
import threading
import traceback
from dataclasses import dataclass

import numpy as np

from tamma_lerobot.robots.mobile_panda.kinematics import PandaKinematics
from tamma_lerobot.robots.mobile_panda.manipulator import StateManipulator

_DONE = object()


@dataclass
class Observation:
    q: np.ndarray  # 7 arm joints (rad)
    gripper_m: float
    base_pose: np.ndarray  # x, y, yaw on the map
    rgb: np.ndarray | None = None
    depth_m: np.ndarray | None = None
    T_map_cam: np.ndarray | None = None


class RunnerStopped(RuntimeError):
    """The policy was reset or closed while its runner thread waited for an observation."""


class RobotProxy(StateManipulator):
    """``StateManipulator`` fed by the policy's observations; ``step()`` hands the pending command to
    ``select_action`` and waits for the next observation."""

    def __init__(self, control_period_s: float, kin: PandaKinematics | None = None):
        super().__init__(control_period_s, kin)
        self._obs: Observation | None = None
        self.obs_queue: queue.Queue = queue.Queue(maxsize=1)
        self.act_queue: queue.Queue = queue.Queue(maxsize=1)
        self.stopped = False

    def update(self, obs: Observation) -> None:
        self._obs = obs
        self.set_state(obs.q, obs.gripper_m, obs.base_pose)

    @property
    def obs(self) -> Observation:
        if self._obs is None:
            raise RuntimeError("robot proxy read before the first observation")
        return self._obs

    @property
    def has_wrist_depth(self) -> bool:
        """Whether the observations carry the wrist camera's depth and pose (what a look needs)."""
        o = self._obs
        return o is not None and o.depth_m is not None and o.T_map_cam is not None and o.rgb is not None

    def wrist_view(self):
        """The latest wrist-camera frame as a ``wrist_camera.WristFrame`` (its intrinsics those of the
        robot's D435 at the stream's size), or None when the observation carries no depth or pose."""
        if not self.has_wrist_depth:
            return None
        o = self.obs
        from tamma_lerobot.geometry.pointcloud import PinholeIntrinsics
        from tamma_lerobot.robots.mobile_panda.geometry import camera_intrinsics
        from tamma_lerobot.robots.mobile_panda.wrist_camera import WristFrame

        h, w = o.depth_m.shape
        intr = PinholeIntrinsics(**camera_intrinsics(w, h))
        return WristFrame(o.rgb, o.depth_m, o.T_map_cam, intr, meta={"name": f"wrist@{self.time_s:.1f}s"})

    def step(self) -> None:
        """One control period: hand the command over, wait for the next observation."""
        if self.stopped:
            raise RunnerStopped("policy reset")
        self.act_queue.put(self.action())
        obs = self.obs_queue.get()
        if obs is _DONE or self.stopped:
            raise RunnerStopped("policy reset")
        self.update(obs)
        self._steps += 1


class RobotLink:
    """Runs ``job(proxy)`` in a thread; ``exchange(obs)`` gives the next action (the hold action once
    the job has finished). ``result`` / ``error`` hold what the job returned or raised."""

    def __init__(self, job, control_period_s: float, kin: PandaKinematics | None = None):
        self.proxy = RobotProxy(control_period_s, kin)
        self.job = job
        self.result = None
        self.error: str | None = None
        self.done = threading.Event()
        self._thread: threading.Thread | None = None

    def _run(self) -> None:
        try:
            self.result = self.job(self.proxy)
        except RunnerStopped:
            pass
        except Exception as err:  # noqa: BLE001 - reported through the policy, the robot holds still
            self.error = f"{type(err).__name__}: {err}"
            self.traceback = traceback.format_exc()
        finally:
            self.done.set()
            try:
                self.proxy.act_queue.put_nowait(_DONE)
            except queue.Full:
                pass

    def exchange(self, obs: Observation) -> np.ndarray:
        p = self.proxy
        if self._thread is None:
            p.update(obs)
            self._thread = threading.Thread(target=self._run, name="tamma-runner", daemon=True)
            self._thread.start()
        elif not self.done.is_set():
            p.obs_queue.put(obs)
        else:
            p.update(obs)
        if self.done.is_set() and p.act_queue.empty():
            return p.hold_action()
        a = p.act_queue.get()
        if a is _DONE:
            return p.hold_action()
        return a

    def stop(self) -> None:
        p = self.proxy
        p.stopped = True
        if self._thread is not None and self._thread.is_alive():
            try:
                p.obs_queue.put_nowait(_DONE)
            except queue.Full:
                pass
            while self._thread.is_alive():  # drain a pending action so the thread can see the stop
                try:
                    p.act_queue.get(timeout=0.05)
                except queue.Empty:
                    pass
                self._thread.join(timeout=0.05)
