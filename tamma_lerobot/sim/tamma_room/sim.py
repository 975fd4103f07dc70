"""``TammaRoomSim``: the Panda on its mobile base in the TaMMa room, stepped at the control rate.

Physics runs at 500 Hz (``scene.TIMESTEP_S``); one ``step()`` holds the latest commands for one control
period:

- base: kinematic differential drive. The commanded body-frame (v, w), clipped to
  ``BASE_MAX_LIN_MPS`` / ``BASE_MAX_ANG_RPS``, is integrated exactly (arcs) and written to the
  slide-x, slide-y, hinge-yaw joints (qpos and qvel) before every physics step, so the base moves
  along its heading only, whatever the arm does; it does not stop at obstacles (``base_in_collision``
  says when it touches one).
- arm: position servos with gravity compensation; the set points ramp linearly from the previous
  target to the new one over the period.
- gripper: a position servo on the finger-width tendon, force-capped at ``GRIPPER_FORCE_N`` per
  finger; the fingers are coupled by an equality constraint. Grasps hold by friction only.

Perception-facing methods (``render_wrist``, ``render_view``) return images, the camera pose and
intrinsics and nothing else; everything named ``ground_truth_*``, ``segmentation``,
``collision_world``, ``liquid_in`` and ``base_in_collision`` is for evaluators, oracles and tests.
"""

from __future__ import annotations

import atexit
import math
import weakref

import mujoco
import numpy as np

from tamma_lerobot.geometry.transforms import from_rt, quat_z, wrap_angle
from .families import SPLITS
from tamma_lerobot.robots.mobile_panda import assets, geometry

from . import objects as O
from . import scene as S

#: the MuJoCo visual group of the robot's geoms (``render_view(hide_robot=True)`` leaves it out)
ROBOT_GEOM_GROUP = 3

_SETTLE_MAX_S, _SETTLE_MIN_S = 2.0, 0.3
OBJECT_SETS = ("catalogue", "families")
STABLE_LIN_MPS, STABLE_ANG_RPS = 0.01, 0.2  # is_stable thresholds


def _close_renderers(renderers: list, at_exit: bool = False) -> None:
    """Close the renderers; ``at_exit`` (a sim nobody closed, collected or at interpreter exit): a GL
    display already torn down (EGL_NOT_INITIALIZED) leaves nothing to free, and the renderer is
    disarmed so that its own ``__del__`` does not try again."""
    while renderers:
        r = renderers.pop()
        try:
            r.close()
        except Exception:  # noqa: BLE001 - only at exit: the context dies with the process
            if not at_exit:
                raise
            ctx = getattr(r, "_gl_context", None)
            if ctx is not None and hasattr(ctx, "_context"):
                ctx._context = None
            r._gl_context = r._mjr_context = None


def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array(quat_z(yaw))


_wrap, _T = wrap_angle, from_rt


class TammaRoomSim:
    """Franka Panda on a SLAMTEC Hermes base in a room of table subscenes; see
    ``robots/mobile_panda/sim_world.md``."""

    def __init__(self, layout: str = "three_tables", seed: int | None = 0, width: int = 640,
                 height: int = 480, control_hz: float = 10.0, max_render_size: tuple[int, int] | None = None,
                 objects: str = "catalogue", split: str = "train"):
        """``objects``: "catalogue" (every room holds the layout's fixed objects of ``objects.catalogue``;
        one model serves every seed) or "families" (each episode seed draws the room's object set from
        ``sim.tamma_room.families`` of ``split``, "train" or "test", and the model is rebuilt for it).
        ``layout``: one of ``scene.LAYOUTS``, or ``tables_<n>`` (3 <= n <= 10: each seed draws n tables,
        their sizes, heights and poses, in a room of 20 m^2 per table; families only), or ``tables``
        (the same with 3-6 tables, their number drawn per seed too)."""
        if S.generated_tables(layout) is not None and objects != "families":  # (raises on an unknown name)
            raise ValueError(f"layout {layout!r} draws its tables per room and holds object families: "
                             "use objects='families' (--env.objects=families)")
        if not control_hz > 0:
            raise ValueError(f"control_hz must be > 0, got {control_hz}")
        if objects not in OBJECT_SETS:
            raise ValueError(f"unknown objects {objects!r}: use one of {OBJECT_SETS}")
        if split not in SPLITS:
            raise ValueError(f"unknown split {split!r}: use one of {SPLITS}")
        self.layout_name = layout
        self.spec = S.LAYOUT_SPECS.get(layout)  # a generated room's: set at every reset
        self.object_set, self.split = objects, split
        self.width, self.height = int(width), int(height)
        # the offscreen buffer holds the wrist size and any other size render_view(size=) will ask for
        self._buffer_size = (self.width, self.height) if not max_render_size else (
            max(self.width, int(max_render_size[0])), max(self.height, int(max_render_size[1])))
        self._dt = 1.0 / float(control_hz)
        self.arm_low, self.arm_high = S.panda_joint_limits()
        if self.spec is not None:
            self._use_spec(self.spec)

        self._by_size: dict[tuple[int, int], mujoco.Renderer] = {}  # (width, height) -> its renderer
        self._renderers: list = []
        self._vopt = mujoco.MjvOption()
        self._vopt.flags[mujoco.mjtVisFlag.mjVIS_ISLAND] = False  # on by default: it recolours by island
        self._vopt.geomgroup[ROBOT_GEOM_GROUP] = 1  # the robot (hidden by default from groups 3-5)
        self._vopt_no_robot = mujoco.MjvOption()
        self._vopt_no_robot.flags[mujoco.mjtVisFlag.mjVIS_ISLAND] = False
        self._vopt_no_robot.geomgroup[ROBOT_GEOM_GROUP] = 0
        weakref.finalize(self, _close_renderers, self._renderers, True)

        self._xml: str | None = None
        if objects == "catalogue":
            cat = O.catalogue()
            self._use_objects({n: cat[n] for n in self.spec.objects}, S.scene_xml(layout, *self._buffer_size))
            #: category -> the object the layout's long task fixes on a surface (``LayoutSpec.anchors``)
            self.anchored_objects = {cat[n].category: n for n in self.spec.anchors}

        self._episode_rng = np.random.default_rng(seed)
        self.episode_seed: int | None = None
        self.room: S.RoomLayout | None = None
        self.reset(seed)

    def _use_spec(self, spec: S.LayoutSpec) -> None:
        """The room's subscenes and obstacle slots (a generated room has its own)."""
        self.spec = spec
        self._sub_specs = {s.name: s for s in spec.subscenes}
        self._obs_specs = {o.name: o for o in spec.obstacle_slots}

    @property
    def room_half(self) -> float:
        """The room's inner wall faces are at x, y = +-room_half (m)."""
        return float(self.spec.room_half)

    def _use_objects(self, specs: dict, xml: str) -> None:
        """Make the model of ``xml`` (holding the objects ``specs``) the simulator's, with every index
        into it; nothing happens when it is the current one (a catalogue room, a family room's seed
        again). A new model closes the renderers (they belong to the old one)."""
        if xml == self._xml:
            return
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.data = mujoco.MjData(self.model)
        self._xml = xml
        self.close()
        m = self.model
        self._n_sub = max(1, int(round(self._dt / m.opt.timestep)))

        jq = lambda j: int(m.joint(j).qposadr[0])  # noqa: E731
        jd = lambda j: int(m.joint(j).dofadr[0])  # noqa: E731
        self._base_q = np.array([jq(j) for j in ("base_x", "base_y", "base_yaw")])
        self._base_d = np.array([jd(j) for j in ("base_x", "base_y", "base_yaw")])
        self._arm_q = np.array([jq(j) for j in assets.ARM_JOINTS])
        self._arm_d = np.array([jd(j) for j in assets.ARM_JOINTS])
        self._finger_q = np.array([jq(j) for j in assets.FINGER_JOINTS])
        self._act_arm = np.array([m.actuator(j).id for j in assets.ARM_JOINTS])
        self._act_vel = np.array([m.actuator(j + "_vel").id for j in assets.ARM_JOINTS])
        self._act_grip = m.actuator("gripper").id
        self._ten_grip = m.tendon("gripper").id
        self._tcp = m.site(S.TCP_SITE).id
        self._hand = m.body("panda_hand").id
        self._cam_wrist = m.camera(S.WRIST_CAMERA).id
        self._cam_view = m.camera(S.VIEW_CAMERA).id
        self._mocap_view = int(m.body_mocapid[m.body("view_rig").id])

        names = list(specs)
        self.object_specs = dict(specs)
        #: the bottle the liquid starts in (the room's first)
        self.liquid_source = next(n for n, sp in specs.items() if sp.category == "bottle")
        self._obj_body = {n: m.body(n).id for n in names}
        self._obj_q = {n: jq(n) for n in names}
        self._obj_d = {n: jd(n) for n in names}
        self._liq_names = [f"liquid_{i:02d}" for i in range(O.LIQUID_PARTICLES)]
        self._liq_body = np.array([m.body(n).id for n in self._liq_names])
        self._liq_q = np.array([jq(n + "_x") for n in self._liq_names])  # x, y, z slides in a row
        self._liq_d = np.array([jd(n + "_x") for n in self._liq_names])
        self._obj_dofs = np.array([self._obj_d[n] + k for n in names for k in range(6)])
        self._liq_dofs = (self._liq_d[:, None] + np.arange(3)).ravel()
        self._mocap = {n: int(m.body_mocapid[m.body(n).id]) for n in [*self._sub_specs, *self._obs_specs]}

        body_root = {}  # body id -> owner name (object, subscene, obstacle, liquid, robot)
        robot_bodies = {m.body("base").id} | {
            b for b in range(m.nbody) if self._is_descendant(b, m.body("base").id)}
        for b in range(1, m.nbody):
            name = m.body(b).name
            if b in robot_bodies:
                body_root[b] = "robot"
            elif name.startswith("liquid_"):
                body_root[b] = "liquid"
            elif name:
                body_root[b] = name
        self._geom_owner = []
        for g in range(m.ngeom):
            gname = m.geom(g).name
            owner = body_root.get(int(m.geom_bodyid[g]))
            if owner is None:  # world body: floor and walls
                owner = "floor" if gname == "floor" else "wall"
            self._geom_owner.append(owner)
        self._robot_geoms = np.array([g for g in range(m.ngeom) if self._geom_owner[g] == "robot"])
        m.geom_group[self._robot_geoms] = ROBOT_GEOM_GROUP  # a visual group only: collisions are unchanged
        self._base_geoms = np.array([g for g in range(m.ngeom) if m.geom_bodyid[g] == m.body("base").id
                                     and m.geom_contype[g]])
        self.label_names = ["none", *names, "liquid", *self._sub_specs, *self._obs_specs,
                            "floor", "wall", "robot"]
        idx = {n: i for i, n in enumerate(self.label_names)}
        self._geom_label = np.array([idx[o] for o in self._geom_owner] + [0], dtype=np.int32)  # [-1] -> 0

    def _is_descendant(self, b: int, root: int) -> bool:
        m = self.model
        while b > 0:
            if b == root:
                return True
            b = int(m.body_parentid[b])
        return False

    # ---- episode ------------------------------------------------------------------------------
    @property
    def control_period_s(self) -> float:
        return self._dt

    @property
    def time_s(self) -> float:
        return float(self.data.time)

    def reset(self, seed: int | None = None) -> None:
        """New episode: sample the room from ``seed`` (or the next seed of the constructor's
        generator; with object families, its object set and model too), robot at the layout's start pose with the arm at ``READY_Q`` and the gripper
        open, then let everything settle (time restarts at 0)."""
        if seed is None:
            seed = int(self._episode_rng.integers(0, 2**31 - 1))
        self.episode_seed = int(seed)
        rng = np.random.default_rng(self.episode_seed)
        if self.object_set == "families":
            self.room, specs = S.sample_family_layout(self.layout_name, rng, self.split)
            self._use_spec(self.room.spec)
            self._use_objects(specs, S.scene_xml(self.layout_name, *self._buffer_size, objects=specs,
                                                 spec=self.room.spec))
            prim = S.primaries(specs)
            self.anchored_objects = {c: prim[c] for c in S.family_room(self.layout_name, self.room.spec).anchors if c in prim}
        else:
            self.room = S.sample_layout(self.layout_name, rng)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        for name, (x, y, yaw) in self.room.subscenes.items():
            d.mocap_pos[self._mocap[name]] = (x, y, 0.0)
            d.mocap_quat[self._mocap[name]] = _yaw_quat(yaw)
        for k, o in enumerate(self.spec.obstacle_slots):
            mid = self._mocap[o.name]
            if o.name in self.room.obstacles:
                x, y, yaw = self.room.obstacles[o.name]
                d.mocap_pos[mid] = (x, y, 0.0)
                d.mocap_quat[mid] = _yaw_quat(yaw)
            else:
                d.mocap_pos[mid] = (2.0 * k, 0.0, S.PARK_Z_M)
                d.mocap_quat[mid] = (1, 0, 0, 0)
        for name, pl in self.room.objects.items():
            a = self._obj_q[name]
            d.qpos[a:a + 3] = (pl.x, pl.y, pl.z + 0.0005)
            d.qpos[a + 3:a + 7] = _yaw_quat(pl.yaw)
        self._pour_liquid_into(self.liquid_source)
        self._base_pose = np.array(self.room.robot_start, float)
        self._cmd = (0.0, 0.0)
        d.qpos[self._base_q] = self._base_pose
        d.qpos[self._arm_q] = assets.READY_Q
        d.qpos[self._finger_q] = geometry.GRIPPER_MAX_WIDTH_M / 2
        self._target_prev = np.array(assets.READY_Q, float)
        self._target = self._target_prev.copy()
        d.ctrl[self._act_arm] = self._target
        d.ctrl[self._act_grip] = geometry.GRIPPER_MAX_WIDTH_M
        mujoco.mj_forward(m, d)
        n_min, n_max = int(_SETTLE_MIN_S / m.opt.timestep), int(_SETTLE_MAX_S / m.opt.timestep)
        for k in range(1, n_max + 1):
            self._substep()
            if k >= n_min and k % 25 == 0 and self.is_stable():
                break
        d.time = 0.0
        mujoco.mj_forward(m, d)

    def _pour_liquid_into(self, container: str) -> None:
        """Put every liquid particle inside ``container`` (layers from its bottom), at rest."""
        d = self.data
        spec = self.object_specs[container]
        a = self._obj_q[container]
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, d.qpos[a + 3:a + 7])
        p = O.liquid_start_positions(spec) @ R.reshape(3, 3).T + d.qpos[a:a + 3]
        for i, qa in enumerate(self._liq_q):
            d.qpos[qa:qa + 3] = p[i]  # the particle bodies sit at the origin at qpos = 0
        d.qvel[self._liq_dofs] = 0.0

    def _substep(self) -> None:
        """One physics step with the kinematic base moving at the current command."""
        m, d = self.model, self.data
        v, w = self._cmd
        x, y, yaw = self._base_pose
        h = m.opt.timestep
        d.qpos[self._base_q] = (x, y, yaw)
        d.qvel[self._base_d] = (v * math.cos(yaw + 0.5 * w * h), v * math.sin(yaw + 0.5 * w * h), w)
        mujoco.mj_step(m, d)
        if abs(w) > 1e-12:
            x += v / w * (math.sin(yaw + w * h) - math.sin(yaw))
            y -= v / w * (math.cos(yaw + w * h) - math.cos(yaw))
        else:
            x += v * math.cos(yaw) * h
            y += v * math.sin(yaw) * h
        self._base_pose = np.array([x, y, yaw + w * h])
        d.qpos[self._base_q] = self._base_pose

    def step(self) -> None:
        """Advance one control period (``control_period_s``) under the latest commands."""
        d = self.data
        q0, q1, n = self._target_prev, self._target, self._n_sub
        d.ctrl[self._act_vel] = (q1 - q0) / (n * self.model.opt.timestep)  # the ramp's velocity
        for k in range(1, n + 1):
            d.ctrl[self._act_arm] = q0 + (k / n) * (q1 - q0)
            self._substep()
        d.ctrl[self._act_vel] = 0.0
        self._target_prev = q1.copy()
        mujoco.mj_forward(self.model, d)

    # ---- commands -------------------------------------------------------------------------------
    def set_base_velocity(self, v: float, w: float) -> tuple[float, float]:
        """Body-frame forward speed ``v`` (m/s) and yaw rate ``w`` (rad/s), held until changed;
        returns them clipped to the base's limits. No lateral velocity (differential drive)."""
        v, w = float(v), float(w)
        if not (math.isfinite(v) and math.isfinite(w)):
            raise ValueError(f"base velocity must be finite, got v={v}, w={w}")
        v = min(max(v, -geometry.BASE_MAX_LIN_MPS), geometry.BASE_MAX_LIN_MPS)
        w = min(max(w, -geometry.BASE_MAX_ANG_RPS), geometry.BASE_MAX_ANG_RPS)
        self._cmd = (v, w)
        return v, w

    def set_arm_target(self, q) -> np.ndarray:
        """Joint targets (7,) rad for the arm servos, clipped to the URDF limits (returned)."""
        q = np.asarray(q, float).reshape(-1)
        if q.shape != (7,) or not np.all(np.isfinite(q)):
            raise ValueError(f"arm target must be 7 finite joint angles (rad), got {q!r}")
        self._target = np.clip(q, self.arm_low, self.arm_high)
        return self._target.copy()

    def set_gripper(self, width_m: float) -> float:
        """Finger opening target (m), clipped to 0 .. GRIPPER_MAX_WIDTH_M (returned); the fingers
        squeeze with at most GRIPPER_FORCE_N each when something is in the way."""
        w = float(width_m)
        if not math.isfinite(w):
            raise ValueError(f"gripper width must be finite, got {width_m!r}")
        w = min(max(w, 0.0), geometry.GRIPPER_MAX_WIDTH_M)
        self.data.ctrl[self._act_grip] = w
        return w

    def teleport_base(self, x: float, y: float, yaw: float) -> None:
        """Put the base at (x, y, yaw) at rest (test and oracle setup only; the arm keeps its joints)."""
        self._base_pose = np.array([x, y, yaw], float)
        self._cmd = (0.0, 0.0)
        self.data.qpos[self._base_q] = self._base_pose
        self.data.qvel[self._base_d] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def teleport_object(self, name: str, T_map_obj: np.ndarray) -> None:
        """Put object ``name`` at rest at ``T_map_obj`` (its frame: the bottom centre), carrying the
        liquid inside it along (test and oracle setup only)."""
        a, dv = self._obj_q[name], self._obj_d[name]
        T = np.asarray(T_map_obj, float)
        spec = self.object_specs[name]
        if spec.interior is not None:  # liquid inside moves along
            b = self._obj_body[name]
            R0, p0 = self.data.xmat[b].reshape(3, 3), self.data.xpos[b]
            local = (self.liquid_positions() - p0) @ R0
            inside = spec.interior.contains(local)
            new = local @ T[:3, :3].T + T[:3, 3]
            for i in np.flatnonzero(inside):
                qa = self._liq_q[i]
                self.data.qpos[qa:qa + 3] = new[i]
                self.data.qvel[self._liq_d[i]:self._liq_d[i] + 3] = 0.0
        self.data.qpos[a:a + 3] = T[:3, 3]
        self.data.qpos[a + 3:a + 7] = S.mat_to_quat(T[:3, :3])
        self.data.qvel[dv:dv + 6] = 0.0
        mujoco.mj_forward(self.model, self.data)

    # ---- robot state ----------------------------------------------------------------------------
    def base_pose(self) -> tuple[float, float, float]:
        x, y, yaw = self._base_pose
        return float(x), float(y), _wrap(float(yaw))

    def base_velocity(self) -> tuple[float, float]:
        """The (clipped) body-frame command the base is executing."""
        return self._cmd

    def T_map_base(self) -> np.ndarray:
        return geometry.base_pose_matrix(*self.base_pose())

    def arm_q(self) -> np.ndarray:
        return self.data.qpos[self._arm_q].copy()

    def arm_qd(self) -> np.ndarray:
        return self.data.qvel[self._arm_d].copy()

    def arm_effort(self) -> np.ndarray:
        """Joint torques of the servos incl. gravity compensation (Nm)."""
        return self.data.qfrc_actuator[self._arm_d].copy()

    def arm_target(self) -> np.ndarray:
        return self._target.copy()

    def gripper_width(self) -> float:
        """Distance between the finger pads (m)."""
        return float(self.data.ten_length[self._ten_grip])

    def gripper_force(self) -> float:
        """Gripper servo force per finger (N, negative = squeezing)."""
        return float(self.data.actuator_force[self._act_grip])

    def T_map_tcp(self) -> np.ndarray:
        d = self.data
        return _T(d.site_xmat[self._tcp].reshape(3, 3), d.site_xpos[self._tcp])

    def T_map_hand(self) -> np.ndarray:
        d = self.data
        return _T(d.xmat[self._hand].reshape(3, 3), d.xpos[self._hand])

    def _T_map_cam(self, cam_id: int) -> np.ndarray:
        d = self.data
        return _T(d.cam_xmat[cam_id].reshape(3, 3) @ S._R_CV_TO_MJ, d.cam_xpos[cam_id])

    def T_map_cam(self) -> np.ndarray:
        """Wrist camera pose, OpenCV axes (x right, y down, z forward): p_map = T @ p_cam."""
        return self._T_map_cam(self._cam_wrist)

    def intrinsics(self, size: tuple[int, int] | None = None) -> dict:
        """Pinhole intrinsics of the wrist camera (``size`` = (width, height): the same lens at another
        resolution, as ``render_view(..., size=)`` renders it)."""
        w, h = self._size(size)
        return geometry.camera_intrinsics(w, h)

    # ---- rendering (perception-facing) ----------------------------------------------------------
    def _size(self, size) -> tuple[int, int]:
        if size is None:
            return self.width, self.height
        w, h = (int(x) for x in size)
        vis = self.model.vis.global_
        if not (0 < w <= vis.offwidth and 0 < h <= vis.offheight):
            raise ValueError(f"render size {w}x{h} is outside the simulator's offscreen buffer "
                             f"{vis.offwidth}x{vis.offheight}: build TammaRoomSim with a larger width/height")
        return w, h

    def _get_renderer(self, size: tuple[int, int] | None = None) -> mujoco.Renderer:
        w, h = self._size(size)
        if (w, h) not in self._by_size:
            if not self._renderers:
                atexit.register(_close_renderers, self._renderers, True)
            self._by_size[(w, h)] = mujoco.Renderer(self.model, h, w)
            self._renderers.append(self._by_size[(w, h)])
        return self._by_size[(w, h)]

    def _camera_for(self, T_map_cam) -> tuple[int, np.ndarray]:
        if T_map_cam is None:
            return self._cam_wrist, self.T_map_cam()
        T = np.asarray(T_map_cam, float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ValueError(f"T_map_cam must be a finite 4x4 pose, got shape {T.shape}")
        m, d = self.model, self.data
        d.mocap_pos[self._mocap_view] = T[:3, 3]
        d.mocap_quat[self._mocap_view] = S.mat_to_quat(T[:3, :3] @ S._R_CV_TO_MJ)
        mujoco.mj_kinematics(m, d)  # derived poses only: qpos, qvel and contacts are untouched
        mujoco.mj_camlight(m, d)
        return self._cam_view, self._T_map_cam(self._cam_view)

    def _render(self, T_map_cam, size=None, hide_robot: bool = False) -> dict:
        cam, T = self._camera_for(T_map_cam)
        r = self._get_renderer(size)
        r.update_scene(self.data, camera=cam, scene_option=self._vopt_no_robot if hide_robot else self._vopt)
        rgb = r.render()
        r.enable_depth_rendering()
        try:
            depth = r.render()  # metric z-depth (mujoco.Renderer linearises the depth buffer)
        finally:
            r.disable_depth_rendering()
        depth[(depth > geometry.DEPTH_FAR_M) | (depth < geometry.DEPTH_NEAR_M)] = 0.0
        return {"rgb": rgb, "depth": depth.astype(np.float32, copy=False), "T_map_cam": T,
                "intrinsics": self.intrinsics(size)}

    def render_wrist(self) -> dict:
        """The wrist RGB-D frame: rgb uint8 (H, W, 3), depth float32 (H, W) metric z-depth in metres
        (0 = no return: nearer than DEPTH_NEAR_M or beyond DEPTH_FAR_M), T_map_cam (OpenCV axes) and
        intrinsics (``geometry.camera_intrinsics(width, height)``)."""
        return self._render(None)

    def render_view(self, T_map_cam: np.ndarray, size: tuple[int, int] | None = None,
                    hide_robot: bool = False) -> dict:
        """The same sensor placed anywhere (room overview and scan views): same dict as ``render_wrist``;
        ``size`` = (width, height) renders the same lens at another resolution (a scan recorded at a
        higher resolution than the control stream). ``hide_robot``: render without the robot, for a
        view the robot itself takes from elsewhere (``scan.sim_scan`` places the camera without
        driving there; the robot left standing at its start is not in the room it would record)."""
        return self._render(T_map_cam, size, hide_robot)

    # ---- ground truth (evaluators, oracles and tests only) --------------------------------------
    def segmentation(self, T_map_cam: np.ndarray | None = None, size: tuple[int, int] | None = None,
                     hide_robot: bool = False) -> dict:
        """Ground-truth masks from the wrist camera (or a camera at ``T_map_cam``; ``size`` and
        ``hide_robot`` as in ``render_view``): ``labels`` int32 (H, W) indexing ``label_names`` (0 =
        none), ``geom_ids`` int32 (H, W) (-1 = none)."""
        cam, _ = self._camera_for(T_map_cam)
        r = self._get_renderer(size)
        r.update_scene(self.data, camera=cam, scene_option=self._vopt_no_robot if hide_robot else self._vopt)
        r.enable_segmentation_rendering()
        try:
            seg = r.render()
        finally:
            r.disable_segmentation_rendering()
        gid = np.where(seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), seg[..., 0], -1).astype(np.int32)
        return {"labels": self._geom_label[gid], "geom_ids": gid, "label_names": list(self.label_names)}

    def view_segmentation(self, view) -> dict:
        """``segmentation`` of a posed view (``perception.views.RGBDView``) as it was rendered: at its
        pose and size, without the robot when it was rendered without it (``scan.sim_scan``)."""
        h, w = np.asarray(view.depth).shape[:2]
        return self.segmentation(np.asarray(view.T_map_cam, float), size=(w, h),
                                 hide_robot=bool((getattr(view, "meta", None) or {}).get("robot_hidden")))

    def _support_of(self, p_bottom: np.ndarray) -> tuple[str | None, str | None]:
        for name, (x, y, yaw) in self.room.subscenes.items():
            sub = self._sub_specs[name]
            c, s = math.cos(yaw), math.sin(yaw)
            dx, dy = p_bottom[0] - x, p_bottom[1] - y
            lx, ly = c * dx + s * dy, -s * dx + c * dy
            if abs(lx) > sub.size[0] / 2 + 0.02 or abs(ly) > sub.size[1] / 2 + 0.02:
                continue
            best = None
            for surf in sub.surfaces():
                dz = p_bottom[2] - surf.height
                if -0.03 < dz < 0.5 and (best is None or dz < best[0]):
                    best = (dz, surf.name)
            if best is not None:
                return name, best[1]
        return None, None

    def ground_truth_objects(self) -> list[dict]:
        """Every object: name, category, colour, size (bounding box x, y, z in its frame, m), T_map_obj
        (4x4; origin at the bottom centre), centre (map xyz of its bounding-box centre), table (the
        subscene it is on or above, else None) and surface."""
        d = self.data
        out = []
        for name, spec in self.object_specs.items():
            b = self._obj_body[name]
            T = _T(d.xmat[b].reshape(3, 3), d.xpos[b])
            cx = spec.params.get("bbox_centre_x", 0.0)
            centre = T[:3, :3] @ [cx, 0.0, spec.height_m / 2] + T[:3, 3]
            table, surface = self._support_of(T[:3, 3])
            out.append({"name": name, "category": spec.category, "colour": spec.colour,
                        "size": tuple(spec.size), "mass_kg": spec.mass_kg, "T_map_obj": T, "centre": centre,
                        "table": table, "surface": surface})
        return out

    def ground_truth_tables(self) -> list[dict]:
        """Every subscene: name, kind (table/shelf/sink), centre (map x, y of the footprint centre), size
        (footprint along its local x, y), height (top surface), yaw, surfaces (support rectangles in the
        map: name, centre, size, height, yaw, clearance) and, for a sink, the basin."""
        out = []
        for name, (x, y, yaw) in self.room.subscenes.items():
            sub = self._sub_specs[name]
            R = S.rot2(yaw)
            surfs = [{"name": s.name, "centre": tuple(np.array([x, y]) + R @ s.centre), "size": tuple(s.size),
                      "height": s.height, "yaw": yaw, "clearance": s.clearance} for s in sub.surfaces()]
            e = {"name": name, "kind": sub.kind, "centre": (x, y), "size": tuple(sub.size),
                 "height": sub.height, "yaw": yaw, "surfaces": surfs}
            if sub.kind == "sink":
                (x0, x1), (y0, y1) = S.SINK_BASIN_X, S.SINK_BASIN_Y
                e["basin"] = {"centre": tuple(np.array([x, y]) + R @ [(x0 + x1) / 2, (y0 + y1) / 2]),
                              "size": (x1 - x0, y1 - y0), "bottom_height": S.SINK_BASIN_BOTTOM, "yaw": yaw}
            out.append(e)
        return out

    def ground_truth_obstacles(self) -> list[dict]:
        """Obstacles present in this episode: name, kind (box/chair), centre (x, y), size (x, y,
        height), yaw."""
        return [{"name": n, "kind": self._obs_specs[n].kind, "centre": (x, y),
                 "size": tuple(self._obs_specs[n].size), "yaw": yaw}
                for n, (x, y, yaw) in self.room.obstacles.items()]

    def collision_world(self, include_liquid: bool = False) -> list[dict]:
        """Every shape of the room and its objects (not the robot) in the map frame, for planners
        mirroring the scene (e.g. with coal): name, owner (object / subscene / obstacle / wall / floor /
        liquid), dynamic (moves), type (box, cylinder, sphere, plane), size (box: full side lengths;
        cylinder: radius, length along its z; sphere: radius; plane: ()), T (4x4)."""
        m, d = self.model, self.data
        present = {*self.room.subscenes, *self.room.obstacles, *self.object_specs, "wall", "floor"}
        if include_liquid:
            present.add("liquid")
        types = {int(mujoco.mjtGeom.mjGEOM_BOX): "box", int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder",
                 int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere", int(mujoco.mjtGeom.mjGEOM_PLANE): "plane"}
        out = []
        for g in range(m.ngeom):
            owner = self._geom_owner[g]
            if owner not in present or not m.geom_contype[g]:
                continue
            t = types[int(m.geom_type[g])]
            s = m.geom_size[g]
            size = {"box": (2 * s[0], 2 * s[1], 2 * s[2]), "cylinder": (s[0], 2 * s[1]), "sphere": (s[0],),
                    "plane": ()}[t]
            out.append({"name": m.geom(g).name, "owner": owner, "dynamic": owner in self.object_specs or
                        owner == "liquid", "type": t, "size": tuple(float(v) for v in size),
                        "T": _T(d.geom_xmat[g].reshape(3, 3), d.geom_xpos[g])})
        return out

    def liquid_positions(self) -> np.ndarray:
        """(N, 3) map positions of the liquid particles."""
        return self.data.xpos[self._liq_body].copy()

    def liquid_in(self, container: str) -> float:
        """Millilitres of liquid (particles whose centre is inside the container's interior)."""
        spec = self.object_specs.get(container)
        if spec is None or spec.interior is None:
            raise KeyError(f"{container!r} is not a container here: "
                           f"{sorted(n for n, s in self.object_specs.items() if s.interior is not None)}")
        b = self._obj_body[container]
        R, p = self.data.xmat[b].reshape(3, 3), self.data.xpos[b]
        local = (self.liquid_positions() - p) @ R
        return float(spec.interior.contains(local).sum() * O.LIQUID_ML_PER_PARTICLE)

    def base_in_collision(self) -> bool:
        """Whether the base touches (penetrates) a wall, subscene, obstacle or object."""
        d = self.data
        n = d.ncon
        if n == 0:
            return False
        geom = d.contact.geom[:n]
        hit = np.isin(geom, self._base_geoms).any(1) & (d.contact.dist[:n] < 0)
        return bool(hit.any())

    def arm_contacts(self) -> list[tuple[str, str]]:
        """(robot geom, other geom) pairs of the arm and gripper in contact now."""
        d, m = self.data, self.model
        out = []
        for i in range(d.ncon):
            g1, g2 = (int(v) for v in d.contact.geom[i])
            r1, r2 = g1 in self._robot_geoms, g2 in self._robot_geoms
            if r1 != r2:
                a, b = (g1, g2) if r1 else (g2, g1)
                out.append((m.geom(a).name, m.geom(b).name))
        return out

    def objects_touching_robot(self) -> set[str]:
        """Names of the room's objects that the arm or gripper touches now (ground truth: whether the
        robot has let go of what it placed)."""
        d = self.data
        out = set()
        for i in range(d.ncon):
            g1, g2 = (int(v) for v in d.contact.geom[i])
            r1, r2 = g1 in self._robot_geoms, g2 in self._robot_geoms
            if r1 != r2:
                name = self.label_names[self._geom_label[g2 if r1 else g1]]
                if name in self.object_specs:
                    out.add(name)
        return out

    def is_stable(self, lin_tol: float = STABLE_LIN_MPS, ang_tol: float = STABLE_ANG_RPS,
                  liquid: bool = True) -> bool:
        """Every object (and, with ``liquid``, every liquid particle) moves slower than ``lin_tol`` m/s
        and ``ang_tol`` rad/s."""
        v = self.data.qvel[self._obj_dofs].reshape(-1, 6)
        lin = np.linalg.norm(v[:, :3], axis=1).max()
        if liquid:
            lin = max(lin, np.linalg.norm(self.data.qvel[self._liq_dofs].reshape(-1, 3), axis=1).max())
        return bool(lin < lin_tol and np.linalg.norm(v[:, 3:], axis=1).max() < ang_tol)

    def close(self) -> None:
        _close_renderers(self._renderers)
        self._by_size.clear()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
