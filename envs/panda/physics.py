"""Kinematic queries on the Panda model: end-effector pose, Jacobian, contacts."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from bcf_trl.envs.panda.model import EE_SITE, TABLE_GEOM


@dataclass(frozen=True)
class ContactReport:
    """What the collision pass found at one configuration.

    Attributes:
        collision: some non-adjacent link pair, or a link and the table, penetrate.
        table: the penetrating pairs include a link and the table.
        table_distance: smallest signed link-table distance among the pairs closer
            than the table's margin (``inf`` when there are none).
    """

    collision: bool
    table: bool
    table_distance: float


def manipulability(jacobian: np.ndarray) -> float:
    """Yoshikawa's manipulability sqrt(det(J J^T)).

    Args:
        jacobian: [6, n] end-effector Jacobian.

    Returns:
        The measure, >= 0 (a tiny negative determinant from round-off reads as 0).
    """
    return float(np.sqrt(max(np.linalg.det(jacobian @ jacobian.T), 0.0)))


class PandaKinematics:
    """One world's kinematic state on a compiled Panda model.

    Args:
        model: a model from :func:`bcf_trl.envs.panda.model.build_panda_model`.
    """

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        self.site_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, EE_SITE)
        self.table_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, TABLE_GEOM)
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))

    def set_configuration(self, q: np.ndarray) -> None:
        """Writes q and runs forward kinematics (frames and the Jacobian's motion axes)."""
        self.data.qpos[:] = q
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)  # mj_jac needs cdof and subtree_com

    def ee_position(self) -> np.ndarray:
        """End-effector site position [3] in the base (= world) frame."""
        return self.data.site_xpos[self.site_id].copy()

    def jacobian(self) -> np.ndarray:
        """The [6, 7] end-effector Jacobian (linear rows first), base frame."""
        mujoco.mj_jacSite(self.model, self.data, self._jacp, self._jacr, self.site_id)
        return np.concatenate([self._jacp, self._jacr], axis=0)

    def contacts(self) -> ContactReport:
        """Runs collision detection at the current configuration.

        MuJoCo already leaves out adjacent links (parent-child filter, plus an
        explicit exclude for the world-welded base), so every contact left is a
        self-collision between non-adjacent links or a link touching the table.
        """
        mujoco.mj_collision(self.model, self.data)
        collision = table = False
        table_distance = np.inf
        for k in range(self.data.ncon):
            contact = self.data.contact[k]
            with_table = self.table_id in (contact.geom1, contact.geom2)
            if with_table:
                table_distance = min(table_distance, float(contact.dist))
            if contact.dist < 0.0:
                collision = True
                table = table or with_table
        return ContactReport(collision=collision, table=table, table_distance=table_distance)


__all__ = ["ContactReport", "PandaKinematics", "manipulability"]
