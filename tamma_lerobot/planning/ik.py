"""Inverse kinematics on pinocchio: damped least squares on a frame's 6-D error (SE(3) log).

Generic over any pinocchio model and frame; ``arx5_ik()`` builds the ARX5 X5 from the same MJCF
the simulator runs (``tamma_lerobot.sim.arx5_desk.model``), so IK and simulation share one set of
kinematic numbers. Joint limits are enforced on every iterate; several seeds (the given one, home,
then random configurations from a fixed generator) are tried before giving up with ``IKError``.
"""

from __future__ import annotations

import functools
import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


class IKError(RuntimeError):
    """No solution. ``rejected`` holds the converged configurations an ``accept`` filter turned down
    (empty when no seed converged, i.e. the pose is likely out of reach)."""

    def __init__(self, message: str, rejected: list[np.ndarray] | None = None):
        super().__init__(message)
        self.rejected = list(rejected or [])


@dataclass
class IKResult:
    q: np.ndarray
    position_error_m: float
    rotation_error_rad: float
    iterations: int


class PinocchioIK:
    def __init__(self, model, frame: str, low: np.ndarray, high: np.ndarray, home: np.ndarray | None = None,
                 pos_tol_m: float = 1e-4, rot_tol_rad: float = 1e-3, max_iter: int = 200, damping: float = 1e-6,
                 restarts: int = 12, seed: int = 0):
        import pinocchio as pin

        self.pin = pin
        self.model = model
        self.data = model.createData()
        if not model.existFrame(frame):
            raise ValueError(f"frame {frame!r} not in the pinocchio model")
        self.frame_id = model.getFrameId(frame)
        self.low, self.high = np.asarray(low, float), np.asarray(high, float)
        self.home = None if home is None else np.asarray(home, float)
        self.pos_tol, self.rot_tol = pos_tol_m, rot_tol_rad
        self.max_iter, self.damping, self.restarts = max_iter, damping, restarts
        self._rng_seed = seed

    def fk(self, q: np.ndarray) -> np.ndarray:
        pin = self.pin
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, float))
        return self.data.oMf[self.frame_id].homogeneous.copy()

    def _solve_from(self, target, q0) -> IKResult:
        pin = self.pin
        q = np.clip(np.asarray(q0, float), self.low, self.high)
        for it in range(self.max_iter):
            pin.framesForwardKinematics(self.model, self.data, q)
            current = self.data.oMf[self.frame_id]
            # error in the world-aligned frame at the tool (LOCAL_WORLD_ALIGNED)
            err6 = pin.log6(current.actInv(target)).vector
            R = current.rotation
            err = np.concatenate([R @ err6[:3], R @ err6[3:]])
            pe, re = float(np.linalg.norm(err[:3])), float(np.linalg.norm(err[3:]))
            if pe < self.pos_tol and re < self.rot_tol:
                return IKResult(q, pe, re, it)
            J = pin.computeFrameJacobian(self.model, self.data, q, self.frame_id, pin.LOCAL_WORLD_ALIGNED)
            JJt = J @ J.T + self.damping * np.eye(6)
            dq = J.T @ np.linalg.solve(JJt, err)
            step = float(np.max(np.abs(dq)))
            if step > 0.3:  # trust region: big jumps overshoot on a 6-DoF arm
                dq *= 0.3 / step
            q = np.clip(q + dq, self.low, self.high)
        return IKResult(q, pe, re, self.max_iter)

    def converged(self, r: IKResult) -> bool:
        return r.position_error_m < self.pos_tol and r.rotation_error_rad < self.rot_tol

    def solve(self, T_target: np.ndarray, q_init: np.ndarray | None = None, *,
              accept: Callable[[np.ndarray], bool] | None = None, restarts: int | None = None,
              use_home: bool = True) -> IKResult:
        """First converged solution over the seeds (``q_init``, home unless ``use_home`` is False, then
        ``restarts`` random ones) that ``accept`` (e.g. "not in collision") takes."""
        pin = self.pin
        T = np.asarray(T_target, float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise IKError(f"IK target must be a finite 4x4 pose, got shape {T.shape}")
        target = pin.SE3(T[:3, :3], T[:3, 3])
        rng = np.random.default_rng(self._rng_seed)
        seeds = [s for s in (q_init, self.home if use_home else None) if s is not None]
        seeds += [rng.uniform(self.low, self.high) for _ in range(self.restarts if restarts is None else restarts)]
        best, rejected = None, []
        for q0 in seeds:
            r = self._solve_from(target, q0)
            if self.converged(r):
                if accept is None or accept(r.q):
                    return r
                rejected.append(r.q)
                continue
            if best is None or r.position_error_m + 0.1 * r.rotation_error_rad < (
                    best.position_error_m + 0.1 * best.rotation_error_rad):
                best = r
        if rejected:
            raise IKError(f"IK reached tcp at {np.round(T[:3, 3], 3).tolist()} from {len(rejected)} seed(s) but "
                          "every solution was rejected by the accept filter", rejected)
        if best is None:
            raise IKError("IK was given no seeds (q_init=None, use_home=False, restarts=0)")
        raise IKError(
            f"no IK solution for tcp at {np.round(T[:3, 3], 3).tolist()} within {self.pos_tol * 1e3:.1f} mm / "
            f"{np.degrees(self.rot_tol):.2f} deg (best {best.position_error_m * 1e3:.1f} mm, "
            f"{np.degrees(best.rotation_error_rad):.1f} deg): the pose is likely out of reach"
        )


@functools.lru_cache(maxsize=1)
def _arx5_model():
    import pinocchio as pin

    from tamma_lerobot.sim.arx5_desk import model as arm

    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "arx5.xml")
        with open(path, "w") as f:
            f.write(arm.arm_only_xml())
        full = pin.buildModelFromMJCF(path)
    # lock the fingers: IK moves the six arm joints only
    locked = [full.getJointId(n) for n in ("finger_left", "finger_right") if full.existJointName(n)]
    return pin.buildReducedModel(full, locked, pin.neutral(full))


def arx5_ik(**kw) -> PinocchioIK:
    from tamma_lerobot.sim.arx5_desk import HOME_Q, JOINT_HIGH, JOINT_LOW

    return PinocchioIK(_arx5_model(), "tcp", JOINT_LOW, JOINT_HIGH, home=HOME_Q, **kw)
