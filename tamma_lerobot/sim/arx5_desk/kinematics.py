"""Forward and inverse kinematics of the tcp site, on MuJoCo's own model.

Both run on a private ``MjData`` (never the simulation's), so calling them does not disturb
the physics. IK is damped least squares on the 6x6 site Jacobian from ``mj_jacSite``, with
the joint limits enforced by clipping every iterate; it restarts from a few other seeds
(home pose, random configurations from a fixed generator) before giving up.
"""

from __future__ import annotations

import mujoco
import numpy as np

from .model import JOINT_HIGH, JOINT_LOW, JOINT_NAMES


class IKError(RuntimeError):
    """The IK solver found no joint configuration within tolerance for the target pose."""


def rotvec_between(R_from: np.ndarray, R_to: np.ndarray) -> np.ndarray:
    """Rotation vector w (world frame) with exp([w]) @ R_from = R_to."""
    R = R_to @ R_from.T
    cos = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    angle = float(np.arccos(cos))
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if angle < 1e-7:
        return 0.5 * v
    if np.pi - angle < 1e-4:  # near pi: axis from the symmetric part
        B = (R + np.eye(3)) / 2.0
        axis = B[:, int(np.argmax(np.diag(B)))]
        axis = axis / np.linalg.norm(axis)
        if axis @ v < 0:
            axis = -axis
        return angle * axis
    return angle / (2.0 * np.sin(angle)) * v


class Kinematics:
    """FK/IK of a site (default ``tcp``) over the six arm joints of ``model``."""

    def __init__(
        self,
        model: mujoco.MjModel,
        site: str = "tcp",
        joint_names=JOINT_NAMES,
        low: np.ndarray = JOINT_LOW,
        high: np.ndarray = JOINT_HIGH,
        home: np.ndarray | None = None,
    ):
        self.model = model
        self.data = mujoco.MjData(model)
        self.site_id = model.site(site).id
        jids = [model.joint(j).id for j in joint_names]
        self.qpos_idx = np.array([model.jnt_qposadr[j] for j in jids])
        self.dof_idx = np.array([model.jnt_dofadr[j] for j in jids])
        self.low = np.asarray(low, dtype=np.float64)
        self.high = np.asarray(high, dtype=np.float64)
        self.home = None if home is None else np.asarray(home, dtype=np.float64)
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))

    def _set(self, q: np.ndarray) -> None:
        self.data.qpos[self.qpos_idx] = q
        mujoco.mj_kinematics(self.model, self.data)

    def fk(self, q: np.ndarray) -> np.ndarray:
        """4x4 pose of the site in the world (= arm base) frame for joint angles q (6,)."""
        self._set(np.asarray(q, dtype=np.float64))
        T = np.eye(4)
        T[:3, :3] = self.data.site_xmat[self.site_id].reshape(3, 3)
        T[:3, 3] = self.data.site_xpos[self.site_id]
        return T

    def _solve_from(self, T, q0, pos_tol, rot_tol, max_iters, damping, rot_weight):
        q = np.clip(np.asarray(q0, dtype=np.float64).copy(), self.low, self.high)
        p_t, R_t = T[:3, 3], T[:3, :3]
        err_p = err_r = np.inf
        for _ in range(max_iters):
            self._set(q)
            p = self.data.site_xpos[self.site_id]
            R = self.data.site_xmat[self.site_id].reshape(3, 3)
            e_p = p_t - p
            e_r = rotvec_between(R, R_t)
            err_p, err_r = float(np.linalg.norm(e_p)), float(np.linalg.norm(e_r))
            if err_p <= pos_tol and err_r <= rot_tol:
                return q, err_p, err_r
            mujoco.mj_comPos(self.model, self.data)
            mujoco.mj_jacSite(self.model, self.data, self._jacp, self._jacr, self.site_id)
            J = np.vstack([self._jacp[:, self.dof_idx], rot_weight * self._jacr[:, self.dof_idx]])
            e = np.concatenate([e_p, rot_weight * e_r])
            dq = J.T @ np.linalg.solve(J @ J.T + damping**2 * np.eye(6), e)
            n = np.abs(dq).max()
            if n > 0.3:  # keep each iterate in the linear regime
                dq *= 0.3 / n
            q = np.clip(q + dq, self.low, self.high)
        return q, err_p, err_r

    def ik(
        self,
        T_target: np.ndarray,
        q_init: np.ndarray | None = None,
        *,
        pos_tol: float = 1e-4,
        rot_tol: float = 1e-3,
        max_iters: int = 100,
        restarts: int = 20,
        damping: float = 1e-2,
        rot_weight: float = 0.3,
    ) -> np.ndarray:
        """Joint angles (6,) within the limits that put the site at ``T_target`` (4x4, base
        frame); tolerances in metres and radians. Raises :class:`IKError` otherwise."""
        T = np.asarray(T_target, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise IKError(f"IK target must be a finite 4x4 pose in the base frame, got shape {T.shape}")
        seeds = []
        if q_init is not None:
            seeds.append(np.asarray(q_init, dtype=np.float64).reshape(6))
        if self.home is not None:
            seeds.append(self.home)
        rng = np.random.default_rng(0)  # fixed: IK is a deterministic function of its inputs
        best = (np.inf, np.inf)
        for k in range(len(seeds) + restarts):
            q0 = seeds[k] if k < len(seeds) else rng.uniform(self.low, self.high)
            q, ep, er = self._solve_from(T, q0, pos_tol, rot_tol, max_iters, damping, rot_weight)
            if ep <= pos_tol and er <= rot_tol:
                return q
            if ep + 0.1 * er < best[0] + 0.1 * best[1]:
                best = (ep, er)
        p = np.round(T[:3, 3], 4).tolist()
        raise IKError(
            f"IK did not converge for tcp target {p} m: best error {best[0] * 1e3:.1f} mm / "
            f"{np.degrees(best[1]):.2f} deg after {len(seeds) + restarts} starts; the pose is out of "
            "reach or needs joints beyond their limits"
        )


__all__ = ["IKError", "Kinematics", "rotvec_between"]
