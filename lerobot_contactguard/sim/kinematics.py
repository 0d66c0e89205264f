"""Inverse kinematics of the right ViperX arm, solved on a scratch copy of the scene's MuJoCo model."""

from __future__ import annotations

import numpy as np

ARM_PREFIX = "vx300s_right"
ARM_JOINTS = ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate")
GRIPPER_BODY = f"{ARM_PREFIX}/gripper_link"
GRASP_DEPTH = 0.125
"""Distance (m) from the gripper link along its approach axis to the grasp point between the finger pads."""


def top_down_rotation(yaw: float) -> np.ndarray:
    """(3, 3) gripper orientation pointing straight down, closing axis rotated by ``yaw`` (rad) about z.

    Columns are the gripper's x (approach, world -z), y (finger closing axis) and z axes; ``yaw = 0`` closes
    the fingers along world y, as in gym-aloha's start pose.
    """
    approach = np.array([0.0, 0.0, -1.0])
    closing = np.array([np.sin(yaw), -np.cos(yaw), 0.0])
    return np.stack([approach, closing, np.cross(approach, closing)], axis=1)


class RightArmIK:
    """Damped least-squares IK for the right arm's grasp point (position + orientation)."""

    def __init__(self, physics, damping: float = 1e-3, iterations: int = 60, tolerance: float = 1e-4):
        import mujoco

        self._mujoco = mujoco
        self._model = physics.model.ptr
        self._data = mujoco.MjData(self._model)
        self._data.qpos[:] = physics.data.qpos
        self._body = mujoco.mj_name2id(self._model, mujoco.mjtObj.mjOBJ_BODY, GRIPPER_BODY)
        joint_ids = [
            mujoco.mj_name2id(self._model, mujoco.mjtObj.mjOBJ_JOINT, f"{ARM_PREFIX}/{j}") for j in ARM_JOINTS
        ]
        self._qpos_idx = np.array([self._model.jnt_qposadr[j] for j in joint_ids])
        self._dof_idx = np.array([self._model.jnt_dofadr[j] for j in joint_ids])
        self._low = self._model.jnt_range[joint_ids, 0]
        self._high = self._model.jnt_range[joint_ids, 1]
        self.damping, self.iterations, self.tolerance = damping, iterations, tolerance

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Joint angles (6,) -> grasp point (3,) and gripper rotation (3, 3) in world coordinates."""
        self._data.qpos[self._qpos_idx] = q
        self._mujoco.mj_kinematics(self._model, self._data)
        rot = self._data.xmat[self._body].reshape(3, 3).copy()
        return self._data.xpos[self._body] + GRASP_DEPTH * rot[:, 0], rot

    def solve(self, position: np.ndarray, rotation: np.ndarray, q_init: np.ndarray) -> np.ndarray:
        """Joint angles (6,) that put the grasp point at ``position`` (3,) with ``rotation`` (3, 3)."""
        mujoco, model, data = self._mujoco, self._model, self._data
        q = np.array(q_init, dtype=float)
        jac_pos, jac_rot = np.zeros((3, model.nv)), np.zeros((3, model.nv))
        for _ in range(self.iterations):
            point, rot = self.forward(q)
            err_rot = 0.5 * sum(np.cross(rot[:, i], rotation[:, i]) for i in range(3))
            err = np.concatenate([position - point, err_rot])  # (6,)
            if np.linalg.norm(err) < self.tolerance:
                break
            mujoco.mj_comPos(model, data)
            mujoco.mj_jac(model, data, jac_pos, jac_rot, point, self._body)
            jac = np.concatenate([jac_pos[:, self._dof_idx], jac_rot[:, self._dof_idx]])  # (6, 6)
            step = jac.T @ np.linalg.solve(jac @ jac.T + self.damping * np.eye(6), err)
            q = np.clip(q + step, self._low, self._high)
        return q
