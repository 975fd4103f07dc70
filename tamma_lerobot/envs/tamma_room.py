"""``--env.type=tamma_room``: TaMMa's cross-subscene tasks in the simulated room, for ``lerobot-eval``.

Each episode is a new randomised room (the episode's seed; ``robots/mobile_panda/sim_world.md``;
with ``--env.objects=families`` its objects too, drawn from ``--env.object_split``'s instance set of
``tamma_lerobot.sim.tamma_room.families``) and one task of ``task`` (pick_place, stack, pour, tidy_up) whose object and target stand on
different tables, given to the policy as a sentence in one of TaMMa's four forms
(``task_description``):

- "Move the red cup to the brown basket", "Stack the green cube onto the blue cube",
  "Pour the liquid in the green bottle into the blue mug", "Tidy up table_1 with the brown basket".

Observation (what the robot's sensors give, nothing else): ``pixels.wrist`` (H, W, 3) uint8 RGB,
``wrist_depth`` (H, W) float32 metres (0 = no return; with ``noise=true`` the D435-like model),
``wrist_pose`` T_map_cam as (x, y, z, qw, qx, qy, qz), ``agent_pos`` = 7 arm joints (rad), gripper
opening (m), base pose on the map (x, y m, yaw rad). Action (10): 7 joint targets, gripper opening,
body-frame base velocity (v m/s, w rad/s), through the mobile Panda's safety clipping (joint limits,
0.2 rad per step, URDF velocities, TCP at most 0.2 m/s, base speed caps).

What a deployed robot has besides its sensors is published on the rig for the policy (in-process,
``tamma_lerobot.rig``; ``eval.batch_size=1``): ``scan`` (the episode's posed RGB-D scan:
``views.sim_scan``, the planned scan views rendered where the wrist camera would be, without
spending the time to drive there) and ``base_map`` (the base's occupancy grid, as the Hermes SLAM
map gives it). The policy never sees ground truth.

With ``--env.scan_drive=true`` the scan is recorded by driving instead
(``sim.tamma_room.scan.driven_scan``): the ``tamma_scanner`` teleoperator's program drives a
``tamma_mobile_panda`` (goal mode, the ``sim`` backend on this env's own simulator, on a rig private
to the env) to each subscene's base stations and planned wrist views, and the wrist frame at each view
it marks is a scan view; then room overviews from the map's most open spot. The views' poses are where
the camera really was (the base stops within the follower's 5 cm / 0.05 rad of a station, and the
arm's planned joints are not re-solved for that). Afterwards the room is put back in its state before
the scan (robot at the start pose, arm at ``READY_Q``, clock at 0; the objects, which the scan never
touches, are checked to have moved at most 2 mm, else the reset raises): the episode starts as with
the rendered scan, and the scan's simulated time is reported (``info["scan"]`` at reset and the
episode log's ``scan``: total and per subscene, views planned/recorded, stations skipped, base
distance, CPU s), never added to the episode's clock. It costs CPU: the simulator steps through the
whole scan (the three-table room of seed 0 at 320x240, 12 views per table and 3 overviews: 269
simulated s, 78-85 per table; 64 CPU s where the rendered scan takes 2, on a loaded 2-core machine).

The episode ends at success, at ``episode_length`` steps, or when the policy says it is done
(``policy_done`` on the rig: its runner finished or gave up).

``info``: ``is_success`` (judged from the simulator state by ``oracle.task_success``), ``task``,
``instruction``, ``completion_time_s``; at reset with ``scan_drive``, ``scan`` (the driven scan's
report). ``episode_log`` appends one JSON line per episode.
"""

from __future__ import annotations

import functools
import json
import math
import time
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_STATE

from tamma_lerobot import rig as rigs
from tamma_lerobot.objects.shapes import describe  # noqa: F401 (how instructions name objects)
from tamma_lerobot.vocabulary import ALL_TASK_KINDS

STATE_DIM = 11  # q (7), gripper (1), base x, y, yaw (3)
ACTION_DIM = 10  # q targets (7), gripper (1), base v, w (2)
OBS_WRIST = "observation.images.wrist"
OBS_DEPTH = "observation.wrist_depth"
OBS_POSE = "observation.wrist_pose"
TASK_KINDS = ALL_TASK_KINDS  # long: the paper's four-subscene task
# simulated seconds per episode (the oracle needs 30-115 s for one object, up to 250 s for a tidy-up)
TASK_SECONDS = {"pick_place": 240, "stack": 240, "pour": 300, "tidy_up": 600, "long": 900}


def resolve_layout(task: str, layout: str | None, objects: str = "catalogue") -> str:
    """The room for a task: ``four_subscenes`` for the long task, else ``three_tables`` unless named
    (``tables_<n>``: n tables drawn per room, with object families)."""
    from tamma_lerobot.sim.tamma_room.scene import generated_tables

    if layout is None:
        return "four_subscenes" if task == "long" else "three_tables"
    if task == "long" and layout != "four_subscenes":
        raise ValueError(f"env.task=long is the four-subscene task (shelf, sink, two tables), not {layout!r}: "
                         "use --env.layout=four_subscenes or leave env.layout out")
    if generated_tables(layout) is not None and objects != "families":  # raises on an unknown name
        raise ValueError(f"env.layout={layout} draws its tables per room and holds object families: "
                         "add --env.objects=families")
    return layout


def episode_seconds(task: str, layout: str) -> float:
    """Simulated seconds an episode of ``task`` gets: ``TASK_SECONDS``, and in a generated room larger
    than the three-table one the longer drives on top (the time grows with the room's side: the
    tasks' drives cross the room, the grasps and places take what they take)."""
    from tamma_lerobot.sim.tamma_room.scene import AREA_PER_SUBSCENE_M2, ROOM_HALF_M, generated_tables

    counts = generated_tables(layout)
    if counts is None:
        return float(TASK_SECONDS[task])
    n = counts[1]  # the largest room the layout draws
    side_ratio = math.sqrt(n * AREA_PER_SUBSCENE_M2) / (2 * ROOM_HALF_M)
    return float(TASK_SECONDS[task]) * max(1.0, side_ratio)


def instruction(task: dict, specs: dict) -> str:
    kind = task["kind"]
    if kind == "pick_place":
        return f"Move the {describe(specs[task['object']])} to the {describe(specs[task['target']])}"
    if kind == "stack":
        return f"Stack the {describe(specs[task['object']])} onto the {describe(specs[task['target']])}"
    if kind == "pour":
        return f"Pour the liquid in the {describe(specs[task['object']])} into the {describe(specs[task['target']])}"
    if kind == "tidy_up":
        return f"Tidy up {task['table']} with the {describe(specs[task.get('into', 'basket')])}"
    if kind == "long":  # the paper's sentence, with the objects named as a user would
        pour, discard, place = task["steps"]
        d = {k: describe(specs[n]) for k, n in (("bottle", pour["object"]), ("pot", pour["target"]),
                                                  ("bin", discard["target"]), ("sponge", place["object"]))}
        return (f"Pour the water from the {d['bottle']} on the shelf into the {d['pot']}, discard the {d['bottle']} "
                f"into the {d['bin']}, and place the {d['sponge']} in the {d['pot']}")
    raise ValueError(f"unknown task kind {kind!r}: use one of {TASK_KINDS}")


def _jsonable(x):
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    return str(x)


def scan_size(width: int, height: int, scan_width: int | None, scan_height: int | None) -> tuple[int, int]:
    """(width, height) of the episode's scan views: the wrist stream's own size unless both
    ``scan_width`` and ``scan_height`` are given (a scan recorded at a higher resolution than the
    control stream, as a D435 records 640x480 while the loop runs on smaller frames)."""
    if (scan_width is None) != (scan_height is None):
        raise ValueError(f"env.scan_width={scan_width} and env.scan_height={scan_height}: give both or neither "
                         "(neither = the wrist camera's width x height)")
    if scan_width is None:
        return int(width), int(height)
    if int(scan_width) <= 0 or int(scan_height) <= 0:
        raise ValueError(f"env.scan_width x env.scan_height must be positive, got {scan_width}x{scan_height}")
    if abs(int(scan_width) * int(height) - int(scan_height) * int(width)) > max(int(width), int(height)):
        raise ValueError(f"env.scan_width x env.scan_height = {scan_width}x{scan_height} has another aspect ratio than "
                         f"the wrist camera's {width}x{height}: the scan is the same lens at another resolution")
    return int(scan_width), int(scan_height)


OBJECT_SETS = ("catalogue", "families")
OBJECT_SPLITS = ("train", "test")


def check_objects(objects: str, object_split: str) -> None:
    """A clear error for ``--env.objects`` / ``--env.object_split`` values the simulator does not know."""
    if objects not in OBJECT_SETS:
        raise ValueError(f"env.objects={objects!r}: use one of {OBJECT_SETS}")
    if object_split not in OBJECT_SPLITS:
        raise ValueError(f"env.object_split={object_split!r}: use one of {OBJECT_SPLITS}")


class TammaRoomEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, task: str = "pick_place", layout: str | None = None, width: int = 320, height: int = 240,
                 control_hz: float = 10.0, episode_length: int | None = None, noise: bool = False,
                 pose_error: bool = False, check_feasible: bool = True, appearance_noise: bool = False,
                 scan_views: int = 20, room_views: int = 3, rig: str = "default", episode_log: str | None = None,
                 max_relative_target: float | None = 0.2, max_tcp_speed_mps: float | None = 0.2,
                 scan_width: int | None = None, scan_height: int | None = None, objects: str = "catalogue",
                 object_split: str = "train", scan_drive: bool = False):
        from tamma_lerobot.robots.mobile_panda.kinematics import PandaKinematics
        from tamma_lerobot.sim.tamma_room import TammaRoomSim

        super().__init__()
        if task not in TASK_KINDS:
            raise ValueError(f"env.task={task!r}: use one of {TASK_KINDS}")
        layout = resolve_layout(task, layout, objects)
        self.task_kind, self.layout = task, layout
        self.scan_size = scan_size(width, height, scan_width, scan_height)
        self.sim = TammaRoomSim(layout=layout, seed=0, width=width, height=height, control_hz=control_hz,
                                max_render_size=self.scan_size, objects=objects, split=object_split)
        self.objects, self.object_split = objects, object_split
        self._max_episode_steps = int(episode_length or episode_seconds(task, layout) * control_hz)
        self.noise, self.scan_views, self.room_views, self.rig = noise, scan_views, room_views, rig
        self.scan_drive = bool(scan_drive)
        self._scan_rig = f"{rig}/driven_scan-{id(self):x}"  # the driven scan's robot and scanner: this env's
        self._scan_report: dict | None = None  # the driven scan's report (sim.tamma_room.scan.driven_scan)
        self.pose_error = bool(pose_error)
        self.check_feasible = bool(check_feasible)
        self.appearance_noise = bool(appearance_noise)
        self._appearance = None  # sim.tamma_room.appearance.Appearance of the episode
        self._infeasible: list[dict] = []  # the episode's drawn tasks that no base pose allows (redrawn)
        self._pose_errors = None  # sim.tamma_room.pose_noise.PoseErrors of the episode
        self.episode_log = episode_log
        self._clock0: tuple[float, float] | None = None  # (process CPU s, wall s) when the instruction was given
        self.max_relative_target, self.max_tcp_speed_mps = max_relative_target, max_tcp_speed_mps
        self._kin = PandaKinematics()
        self.render_mode = "rgb_array"
        self.observation_space = spaces.Dict({
            "pixels": spaces.Dict({"wrist": spaces.Box(0, 255, (height, width, 3), np.uint8)}),
            "wrist_depth": spaces.Box(0.0, np.inf, (height, width), np.float32),
            "wrist_pose": spaces.Box(-np.inf, np.inf, (7,), np.float32),
            "agent_pos": spaces.Box(-np.inf, np.inf, (STATE_DIM,), np.float32),
        })
        self.action_space = spaces.Box(-np.inf, np.inf, (ACTION_DIM,), np.float32)
        self.task: dict | None = None
        self._instruction = ""
        self._steps = 0
        self._completion: float | None = None
        self._todo: list[str] | None = None
        self._seed: int | None = None
        self._rng = np.random.default_rng(0)
        self._last_rgb = None

    # LeRobot's rollout asks every sub-env for this and hands it to the policy as observation["task"]
    def task_description(self) -> str:
        return self._instruction

    def _observation(self) -> dict:
        from tamma_lerobot.robots.mobile_panda.kinematics import matrix_to_pose7

        f = self.sim.render_wrist()
        depth = f["depth"].astype(np.float32)
        if self.noise:
            from tamma_lerobot.sim.tamma_room.sensor_noise import noisy_depth

            depth = noisy_depth(self.sim, f, self._rng).astype(np.float32)
        if self._appearance is not None:
            f = {**f, "rgb": self._appearance.rgb(f["rgb"])}
        self._last_rgb = f["rgb"]
        base, T_map_cam = np.asarray(self.sim.base_pose(), float), f["T_map_cam"]
        if self._pose_errors is not None:  # what the robot believes: the base pose first (it moves the drift)
            true_base = base
            base = self._pose_errors.base_pose(true_base)
            T_map_cam = self._pose_errors.T_map_cam(T_map_cam, true_base, advance=False)
        state = np.r_[self.sim.arm_q(), self.sim.gripper_width(), base].astype(np.float32)
        return {"pixels": {"wrist": f["rgb"]}, "wrist_depth": depth,
                "wrist_pose": matrix_to_pose7(T_map_cam).astype(np.float32), "agent_pos": state}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        from tamma_lerobot.sim.tamma_room.base_map import sim_base_map
        from tamma_lerobot.sim.tamma_room.oracle import oracle_runner, sample_tasks, task_infeasible, task_objects

        super().reset(seed=seed)
        seed = int(seed) if seed is not None else int(self.np_random.integers(0, 2**31 - 1))
        self._seed = seed
        self._rng = np.random.default_rng(seed + 1)
        self.task, self._infeasible = None, []
        for k in range(50):  # a room that allows no (feasible) cross-table task of this kind: the next seed
            self.sim.reset(seed + 100003 * k)
            try:  # every candidate, in the order the seed draws them (the first is the one drawn before)
                cands = sample_tasks(self.sim, np.random.default_rng(seed), self.task_kind, n=10**6)
            except ValueError:
                continue
            checker = oracle_runner(self.sim) if self.check_feasible else None  # one planner per room
            for cand in cands[:8] if self.check_feasible else cands[:1]:
                why = task_infeasible(self.sim, cand, checker) if checker is not None else None
                if why is None:
                    self.task = cand
                    break
                self._infeasible.append({"room_seed": int(self.sim.episode_seed), "task": cand, "why": why})
            if self.task is not None:
                break
        else:
            raise RuntimeError(f"no feasible {self.task_kind} task in 50 rooms from seed {seed} "
                               f"({len(self._infeasible)} drawn tasks no base pose allows)")
        self._todo = task_objects(self.sim, self.task) if self.task_kind == "tidy_up" else None
        self._instruction = instruction(self.task, self.sim.object_specs)
        self._steps, self._completion = 0, None
        base_map = sim_base_map(self.sim)
        rigs.publish(self.rig, "base_map", base_map)
        rigs.publish(self.rig, "room_sim", self.sim)  # read only by policy.world=oracle (an upper bound)
        rigs.publish(self.rig, "policy_done", False)
        if self._appearance is not None:
            self._appearance.restore(self.sim)
            self._appearance = None
        if self.appearance_noise:  # this room's light, before anything is rendered
            from tamma_lerobot.sim.tamma_room.appearance import Appearance

            self._appearance = Appearance(np.random.default_rng([seed, 3]))
            self._appearance.apply(self.sim)
        self.record_scan(seed, base_map)
        obs = self._observation()
        # the instruction is given now: CPU and wall time of the episode count from here (the scan is
        # the robot's own recording, and the memory built from it is cached)
        self._clock0 = (time.process_time(), time.perf_counter())
        info = self._info(False)
        if self._scan_report is not None:
            info["scan"] = self._scan_report
        return obs, info

    def record_scan(self, seed: int, base_map, key_prefix: str = "") -> list:
        """Record the episode's scan of the room as it stands (rendered at the planned views, or by
        driving), through the episode's camera (depth noise, appearance, pose errors), and publish it
        on the rig for the policy. ``reset`` calls it; a benchmark that changes the room after reset
        (a colour chart) calls it again with its own ``key_prefix`` for the scan's cache key."""
        from tamma_lerobot.sim.tamma_room.scan import driven_scan, sim_scan

        self._scan_report = None
        if not self.scan_views:
            views = []
        elif self.scan_drive:  # recorded by driving; the room is then put back as it was (driven_scan)
            views, self._scan_report = driven_scan(self.sim, n_views=self.scan_views,
                                                   room_views=self.room_views, size=self.scan_size,
                                                   grid=base_map, rig=self._scan_rig)
        else:
            views = sim_scan(self.sim, n_views=self.scan_views, room_views=self.room_views,
                             size=self.scan_size)
        if self.noise:  # the scan is taken with the same D435-like wrist camera
            from tamma_lerobot.sim.tamma_room.sensor_noise import noisy_depth

            for v in views:
                v.depth = noisy_depth(self.sim, v, self._rng).astype(np.float32)
        if self._appearance is not None:  # the scan's colours through the same camera
            for v in views:
                v.rgb = self._appearance.rgb(v.rgb)
        self._pose_errors = None
        if self.pose_error:  # the scan's poses as the robot recorded them, in the order it drove
            from tamma_lerobot.sim.tamma_room.pose_noise import PoseErrors

            self._pose_errors = PoseErrors(np.random.default_rng([seed, 2]))
            for v in views:
                true_base = v.meta["base_pose"]
                v.T_map_cam = self._pose_errors.T_map_cam(v.T_map_cam, true_base)
                v.meta["base_pose"] = tuple(float(x) for x in self._pose_errors.base_pose(true_base))
        rigs.publish(self.rig, "scan", {"key": key_prefix + self._room_key(), "views": views})
        return views

    def _room_key(self) -> str:
        """What names the episode's room for caches of its scan: layout and seed, and for object
        families the split (a family room of a seed holds other objects than its catalogue room)."""
        err = ("/pose_error" if self.pose_error else "") + ("/appearance" if self.appearance_noise else "")
        err += "/driven" if self.scan_drive else ""  # a driven scan's views are not the rendered scan's
        if self.objects == "catalogue":
            return f"{self.layout}/{self.sim.episode_seed}{err}"
        return f"{self.layout}/families-{self.object_split}/{self.sim.episode_seed}{err}"

    def _info(self, success: bool) -> dict:
        info = {"is_success": success, "task": json.dumps(self.task), "instruction": self._instruction,
                "completion_time_s": self._completion}
        if self._pose_errors is not None:  # how wrong the robot's base pose is now
            e = self._pose_errors.error
            info["base_pose_error"] = {"xy_m": round(float(np.hypot(e[0], e[1])), 4),
                                       "yaw_deg": round(math.degrees(float(e[2])), 3)}
        return info

    def step(self, action):
        from tamma_lerobot.robots.mobile_panda.mobile_panda import (
            clip_arm_action,
            clip_base_velocity,
            limit_tcp_step,
        )
        from tamma_lerobot.robots.mobile_panda.geometry import GRIPPER_MAX_WIDTH_M

        a = np.asarray(action, dtype=np.float64).reshape(ACTION_DIM)
        if not np.isfinite(a).all():
            raise ValueError(f"tamma_room: action has NaN/inf entries {a.tolist()}: the policy produced no valid command")
        q = self.sim.arm_q()
        target = clip_arm_action(a[:7], q, self.max_relative_target, self.sim.control_period_s)
        if self.max_tcp_speed_mps:
            target = limit_tcp_step(self._kin, q, target, self.max_tcp_speed_mps * self.sim.control_period_s)
        self.sim.set_arm_target(target)
        self.sim.set_gripper(float(np.clip(a[7], 0.0, GRIPPER_MAX_WIDTH_M)))
        v, w, _ = clip_base_velocity(float(a[8]), float(a[9]), np.asarray(self.sim.base_pose()), None)
        self.sim.set_base_velocity(v, w)
        self.sim.step()
        self._steps += 1
        last = self._steps >= self._max_episode_steps or bool(rigs.get(self.rig, "policy_done"))
        success = self._success(final=last)
        if success and self._completion is None:
            self._completion = float(self.sim.time_s)
        truncated = not success and last
        if (success or truncated) and self.episode_log:
            self._log(success)
        return self._observation(), float(success), success, truncated, self._info(success)

    def _success(self, final: bool = False) -> bool:
        """Judged twice a second (a few ms each), and at the episode's last step whatever its number
        (the policy may say it is done at any step)."""
        if self._steps % 5 and self.task_kind != "pour" and not final:
            return False
        self._last_judge = self._judge()
        return all(self._last_judge.values())

    def _judge(self) -> dict[str, bool]:
        """The success test in its parts: the task's goal holds in the simulator (``task_success``)
        and, except for pour, the robot has let go (neither arm nor gripper touches any object) and
        no object moves. (The gripper's width is no test of letting go: a cup held by its rim is
        released at ~2 cm. The liquid counts through the goal, the amount in the target: its beads
        in the pot still moved at 1-2 cm/s 5 s after the sponge went in, and the long task's
        oracle-pose run was failed on that.) A long task's parts also name each step's goal."""
        from tamma_lerobot.sim.tamma_room.oracle import task_success

        if self.task_kind == "long":  # every step's goal, and which of them holds
            steps = {f"step{k}": bool(task_success(self.sim, st)) for k, st in enumerate(self.task["steps"], 1)}
            parts = {"goal": all(steps.values()), **steps}
        else:
            parts = {"goal": bool(task_success(self.sim, self.task, self._todo))}
        if self.task_kind != "pour":
            parts["let_go"] = not self.sim.objects_touching_robot()
            parts["still"] = bool(self.sim.is_stable(liquid=False))
        return parts

    def _log(self, success: bool) -> None:
        rec = {"task_kind": self.task_kind, "seed": self._seed, "room_seed": self.sim.episode_seed,
               "task": self.task, "instruction": self._instruction, "success": success, "steps": self._steps,
               "completion_time_s": self._completion, "noise": self.noise}
        if self.objects != "catalogue":
            rec["objects"], rec["object_split"] = self.objects, self.object_split
        if self._scan_report is not None:  # the driven scan: its simulated time, views, stations, distance
            rec["scan"] = self._scan_report
        if self._infeasible:  # tasks drawn first and redrawn: no base pose allows them
            rec["infeasible_redrawn"] = self._infeasible
        if self._pose_errors is not None:  # the episode's errors: the drift now, the calibration's
            e, T = self._pose_errors.error, self._pose_errors.T_cam_true_cam_believed
            from tamma_lerobot.geometry.transforms import rotation_angle

            rec["pose_error"] = {"base_xy_m": round(float(np.hypot(e[0], e[1])), 4),
                                 "base_yaw_deg": round(math.degrees(float(e[2])), 3),
                                 "driven_m": round(self._pose_errors.driven_m, 2),
                                 "hand_eye_mm": round(1000 * float(np.linalg.norm(T[:3, 3])), 2),
                                 "hand_eye_deg": round(math.degrees(rotation_angle(T[:3, :3])), 3)}
        if self._clock0 is not None:  # process CPU (all threads: policy, planners, simulator) and wall
            rec["cpu_s"] = round(time.process_time() - self._clock0[0], 1)
            rec["wall_s"] = round(time.perf_counter() - self._clock0[1], 1)
        if not success:  # which part of the success test failed at the end (the last step is always judged)
            rec["judge"] = self._last_judge
        policy_report = rigs.get(self.rig, "policy_report")
        now = rigs.get(self.rig, "policy_report_now")
        if callable(now):
            try:  # ended at success while the runner still runs: its report with the times up to now
                policy_report = now()
            except RuntimeError:  # a dict the runner changed while it was read: the last published one
                pass
        if policy_report:
            rec["policy"] = policy_report
        with open(self.episode_log, "a") as f:
            f.write(json.dumps(rec, default=_jsonable) + "\n")

    def render(self) -> np.ndarray:
        return self._last_rgb if self._last_rgb is not None else self.sim.render_wrist()["rgb"]

    def close(self):
        self.sim.close()


@EnvConfig.register_subclass("tamma_room")
@dataclass
class TammaRoomEnvConfig(EnvConfig):
    """TaMMa's simulated room: ``task`` in pick_place, stack, pour, tidy_up, or long (the paper's
    four-subscene task: pour the shelf bottle into the pot, discard the bottle into the basket, put the
    sponge into the pot); ``layout`` three_tables (or four_subscenes; the long task's default; or
    ``tables_<n>``, 3 <= n <= 10, a room of 20 m^2 per table whose n tables, their sizes, heights and
    poses, and its obstacles each seed draws: the paper's 200 m^2 room of 10 subscenes is
    ``tables_10``; or ``tables``: 3-6 tables, their number drawn per seed too; with
    ``objects=families``); ``noise`` turns on the D435-like depth noise of the wrist camera;
    ``appearance_noise`` lights each room differently and gives the RGB a white balance error and
    sensor noise (``sim.tamma_room.appearance``); ``check_feasible`` redraws a task that no base pose allows (an object no grasp reaches, a
    destination the hand cannot get above; ``sim.tamma_room.oracle.task_infeasible``), and the
    episode log lists what was redrawn; ``pose_error`` gives the policy base poses with a SLAM base's drifting localisation error and camera
    poses with a hand-eye calibration error as well (``sim.tamma_room.pose_noise``; the simulator keeps
    the truth);
    ``scan_views`` per subscene for the episode's scan, recorded at ``scan_width`` x ``scan_height``
    (default: the wrist camera's ``width`` x ``height``); ``scan_drive`` records that scan by driving the
    ``tamma_scanner`` program through the room (``sim.tamma_room.scan.driven_scan``) instead of rendering
    the planned views where the camera would be: the views' poses are where the camera really was, the
    scan's simulated time is reported (``info["scan"]`` at reset, the episode log's ``scan``) but not
    added to the episode's clock (the room is put back as it was before the scan), and it costs the CPU
    of simulating the whole scan (about 80 simulated s per table of 12 views; a three-table room took 64
    CPU s instead of 2 on a loaded 2-core machine); ``objects`` catalogue (every room holds the
    same objects) or families (each episode draws its objects from ``tamma_lerobot.sim.tamma_room.families``
    of ``object_split``, train or test: disjoint shapes and colours)."""

    task: str = "pick_place"
    layout: str | None = None  # None: four_subscenes for task=long, else three_tables; tables_<n> (n=3..10); tables
    fps: int = 10
    episode_length: int | None = None
    width: int = 320
    height: int = 240
    noise: bool = False
    pose_error: bool = False  # SLAM base drift and hand-eye error in the poses the policy gets
    check_feasible: bool = True  # redraw a task that no base pose allows (oracle.task_infeasible)
    appearance_noise: bool = False  # lighting per room, white balance and sensor noise on the RGB
    scan_views: int = 20
    room_views: int = 3
    scan_width: int | None = None
    scan_height: int | None = None
    scan_drive: bool = False  # record the scan by driving the tamma_scanner (sim.tamma_room.scan.driven_scan)
    rig: str = "default"
    episode_log: str | None = None
    objects: str = "catalogue"  # catalogue | families
    object_split: str = "train"  # train | test (families only)
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(default_factory=lambda: {
        ACTION: ACTION, "agent_pos": OBS_STATE, "wrist": OBS_WRIST, "wrist_depth": OBS_DEPTH,
        "wrist_pose": OBS_POSE})

    def __post_init__(self):
        if self.task not in TASK_KINDS:
            raise ValueError(f"env.task={self.task!r}: use one of {TASK_KINDS}")
        check_objects(self.objects, self.object_split)
        self.layout = resolve_layout(self.task, self.layout, self.objects)
        scan_size(self.width, self.height, self.scan_width, self.scan_height)  # a clear error now, not at reset
        self.features = {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(ACTION_DIM,)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(STATE_DIM,)),
            "wrist": PolicyFeature(type=FeatureType.VISUAL, shape=(self.height, self.width, 3)),
            "wrist_depth": PolicyFeature(type=FeatureType.STATE, shape=(self.height, self.width)),
            "wrist_pose": PolicyFeature(type=FeatureType.STATE, shape=(7,)),
        }

    @property
    def gym_kwargs(self) -> dict:
        return {"task": self.task, "layout": self.layout, "width": self.width, "height": self.height,
                "control_hz": float(self.fps), "episode_length": self.episode_length, "noise": self.noise,
                "pose_error": self.pose_error, "check_feasible": self.check_feasible,
                "appearance_noise": self.appearance_noise, "scan_views": self.scan_views, "room_views": self.room_views, "rig": self.rig,
                "episode_log": self.episode_log, "scan_width": self.scan_width, "scan_height": self.scan_height,
                "objects": self.objects, "object_split": self.object_split, "scan_drive": self.scan_drive}

    def create_envs(self, n_envs: int, use_async_envs: bool = False) -> dict[str, dict[int, gym.vector.VectorEnv]]:
        if n_envs != 1 or use_async_envs:
            raise ValueError("env.type=tamma_room runs one episode at a time in the evaluating process (the policy "
                             "reads the episode's scan and base map from it): use --eval.batch_size=1 and "
                             "--eval.use_async_envs=false")
        fns = [functools.partial(TammaRoomEnv, **self.gym_kwargs)]
        return {self.type: {0: gym.vector.SyncVectorEnv(fns, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)}}
