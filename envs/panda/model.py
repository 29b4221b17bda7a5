"""The Panda arm on a table, composed programmatically with ``mujoco.MjSpec``.

Each link body sits at its modified-DH frame (with q = 0), so the hinge of joint
i is the body's local z axis and MuJoCo's kinematics reproduce the published DH
chain exactly. Collision shapes are capsules that cover the links; link masses
are the published approximate values, inertias follow from the capsules. The
table is a box whose top face is the plane z = 0 of the robot base frame.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from bcf_trl.envs.panda import kinematics as kin

EE_SITE = "ee_site"
TABLE_GEOM = "table"
JOINT_NAMES: tuple[str, ...] = tuple(f"joint{i}" for i in range(1, kin.NUM_JOINTS + 1))
LINK_NAMES: tuple[str, ...] = tuple(f"link{i}" for i in range(kin.NUM_JOINTS + 1))

# Capsules (fromto in the link's DH frame, radius) covering each link.
_LINK_CAPSULES: dict[str, tuple[tuple[tuple[float, ...], float], ...]] = {
    "link0": (((0.0, 0.0, 0.05, 0.0, 0.0, 0.12), 0.09),),
    "link1": (((0.0, 0.0, -0.19, 0.0, 0.0, -0.03), 0.06),),
    "link2": (((0.0, 0.0, -0.06, 0.0, 0.0, 0.06), 0.06), ((0.0, -0.03, 0.0, 0.0, -0.19, 0.0), 0.06)),
    # The elbow itself is covered by link4's housing, so that the straight arm
    # (q4 -> 0) does not read as link3 touching link5.
    "link3": (((0.0, 0.0, -0.14, 0.0, 0.0, -0.05), 0.06),),
    "link4": (((0.0, 0.0, -0.055, 0.0, 0.0, 0.055), 0.06), ((0.0, 0.0, 0.0, -0.0825, 0.08, 0.0), 0.055)),
    # The forearm narrows toward the wrist so that the folded wrist (q6 ~ 0) clears it.
    "link5": (((0.0, 0.0, -0.27, 0.0, 0.0, -0.16), 0.06), ((0.0, 0.0, -0.16, 0.0, 0.0, -0.10), 0.04)),
    "link6": (((0.0, 0.0, -0.04, 0.0, 0.0, 0.03), 0.05), ((0.0, 0.0, 0.0, 0.088, 0.0, 0.0), 0.05)),
    "link7": (((0.0, 0.0, 0.0, 0.0, 0.0, kin.FLANGE_D - 0.045), 0.045),),
}
# Approximate link masses in kg (link0 is fixed and only carries geometry).
_LINK_MASS: dict[str, float] = {
    "link0": 0.63,
    "link1": 4.97,
    "link2": 0.65,
    "link3": 3.23,
    "link4": 3.59,
    "link5": 1.23,
    "link6": 1.67,
    "link7": 0.74,
}


def dh_body_frame(a: float, d: float, alpha: float) -> tuple[list[float], list[float]]:
    """Position and quaternion (w, x, y, z) of a DH frame (q = 0) in its parent.

    Rot_x(alpha) Trans_x(a) Trans_z(d): the joint rotation Rot_z(q) commutes with
    Trans_z(d), so the hinge can sit at the body origin about the local z axis.

    Args:
        a: link length along the parent's x axis.
        d: link offset along the new z axis.
        alpha: twist about the parent's x axis.

    Returns:
        ``(pos, quat)`` of the child body in the parent body's frame.
    """
    pos = [a, -math.sin(alpha) * d, math.cos(alpha) * d]
    quat = [math.cos(alpha / 2), math.sin(alpha / 2), 0.0, 0.0]
    return pos, quat


def _add_capsules(body: mujoco.MjsBody, name: str) -> None:
    capsules = _LINK_CAPSULES[name]
    for k, (fromto, radius) in enumerate(capsules):
        geom = body.add_geom()
        geom.name = f"{name}_capsule{k}"
        geom.type = mujoco.mjtGeom.mjGEOM_CAPSULE
        geom.fromto = np.asarray(fromto, dtype=np.float64)
        geom.size = np.array([radius, 0.0, 0.0])
        geom.mass = _LINK_MASS[name] / len(capsules)
        geom.rgba = np.array([0.9, 0.9, 0.92, 1.0])


def build_panda_spec(table_half_size: tuple[float, float] = (1.0, 1.0), table_margin: float = 0.0) -> mujoco.MjSpec:
    """Composes the Panda-on-a-table scene.

    Args:
        table_half_size: half extents (x, y) of the table top in metres, centred on the base.
        table_margin: the table's geom margin in metres: link-table pairs closer than
            this are reported as contacts with their signed distance, so one
            collision pass checks both penetration and clearance from the table.

    Returns:
        The editable spec; ``spec.compile()`` gives the model.
    """
    spec = mujoco.MjSpec()
    spec.modelname = "panda_reach"
    spec.compiler.degree = False
    world = spec.worldbody

    table = world.add_geom()
    table.name = TABLE_GEOM
    table.type = mujoco.mjtGeom.mjGEOM_BOX
    table.size = np.array([table_half_size[0], table_half_size[1], 0.025])
    table.pos = np.array([0.0, 0.0, -0.025])  # top face at z = 0
    table.margin = table_margin
    table.rgba = np.array([0.55, 0.4, 0.3, 1.0])

    parent = world.add_body()
    parent.name = "link0"
    _add_capsules(parent, "link0")
    for i in range(kin.NUM_JOINTS):
        pos, quat = dh_body_frame(kin.DH_A[i], kin.DH_D[i], kin.DH_ALPHA[i])
        body = parent.add_body()
        body.name = LINK_NAMES[i + 1]
        body.pos = np.asarray(pos)
        body.quat = np.asarray(quat)
        joint = body.add_joint()
        joint.name = JOINT_NAMES[i]
        joint.type = mujoco.mjtJoint.mjJNT_HINGE
        joint.axis = np.array([0.0, 0.0, 1.0])
        joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        joint.range = np.array([kin.Q_MIN[i], kin.Q_MAX[i]])
        _add_capsules(body, LINK_NAMES[i + 1])
        parent = body

    # link0 is welded to the world, so MuJoCo's parent-child filter does not see
    # the link0-link1 pair; every other adjacent pair is filtered by MuJoCo.
    exclude = spec.add_exclude()
    exclude.bodyname1 = "link0"
    exclude.bodyname2 = "link1"

    site = parent.add_site()
    site.name = EE_SITE
    site.pos = np.array([0.0, 0.0, kin.FLANGE_D])
    site.size = np.array([0.01, 0.0, 0.0])
    return spec


def build_panda_model(table_half_size: tuple[float, float] = (1.0, 1.0), table_margin: float = 0.0) -> mujoco.MjModel:
    """Compiles :func:`build_panda_spec` (same arguments) into an ``MjModel``."""
    return build_panda_spec(table_half_size, table_margin).compile()


__all__ = ["EE_SITE", "JOINT_NAMES", "LINK_NAMES", "TABLE_GEOM", "build_panda_model", "build_panda_spec", "dh_body_frame"]
