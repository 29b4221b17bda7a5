"""The Panda model against an independent modified-DH computation in numpy."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
import torch

from bcf_trl.envs import make_env
from bcf_trl.envs.panda import PandaKinematics, build_panda_model

# The published parameters, written out here rather than imported, so that a typo
# in the package's constants cannot cancel out.
A = [0.0, 0.0, 0.0, 0.0825, -0.0825, 0.0, 0.088]
D = [0.333, 0.0, 0.316, 0.0, 0.384, 0.0, 0.0]
ALPHA = [0.0, -math.pi / 2, math.pi / 2, math.pi / 2, -math.pi / 2, math.pi / 2, math.pi / 2]
D_FLANGE = 0.107
Q_MIN = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
Q_MAX = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])


def _rot_x(t: float) -> np.ndarray:
    c, s = math.cos(t), math.sin(t)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def _rot_z(t: float) -> np.ndarray:
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _trans(x: float, z: float) -> np.ndarray:
    out = np.eye(4)
    out[0, 3], out[2, 3] = x, z
    return out


def dh_flange(q: np.ndarray) -> np.ndarray:
    """Flange pose (4x4) by Craig's convention: Rot_x(alpha) Trans_x(a) Rot_z(q) Trans_z(d)."""
    pose = np.eye(4)
    for i in range(7):
        pose = pose @ _rot_x(ALPHA[i]) @ _trans(A[i], 0.0) @ _rot_z(q[i]) @ _trans(0.0, D[i])
    return pose @ _trans(0.0, D_FLANGE)


def dh_jacobian(q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """6x7 geometric Jacobian of the flange by central differences of the DH chain."""
    jac = np.zeros((6, 7))
    for i in range(7):
        step = np.zeros(7)
        step[i] = h
        plus, minus = dh_flange(q + step), dh_flange(q - step)
        jac[:3, i] = (plus[:3, 3] - minus[:3, 3]) / (2 * h)
        omega = (plus[:3, :3] - minus[:3, :3]) / (2 * h) @ dh_flange(q)[:3, :3].T
        jac[3:, i] = [omega[2, 1], omega[0, 2], omega[1, 0]]
    return jac


def dh_manipulability(q: np.ndarray) -> float:
    """Yoshikawa's manipulability sqrt(det(J J^T)) of the DH Jacobian."""
    jac = dh_jacobian(q)
    return math.sqrt(np.linalg.det(jac @ jac.T))


def random_configurations(n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(Q_MIN, Q_MAX, size=(n, 7))


def test_ready_pose_flange_matches_the_published_value() -> None:
    # Franka's ready pose puts the flange at (0.307, 0, 0.590) m, pointing down.
    pose = dh_flange(np.array([0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4]))
    np.testing.assert_allclose(pose[:3, 3], [0.3069, 0.0, 0.5903], atol=1e-3)
    np.testing.assert_allclose(pose[:3, 2], [0.0, 0.0, -1.0], atol=1e-9)


def test_forward_kinematics_matches_dh_at_100_configurations() -> None:
    world = PandaKinematics(build_panda_model())
    for q in random_configurations(100, seed=0):
        world.set_configuration(q)
        expected = dh_flange(q)
        np.testing.assert_allclose(world.ee_position(), expected[:3, 3], atol=1e-3)
        site_rotation = world.data.site_xmat[world.site_id].reshape(3, 3)
        # Orientation: angle of the relative rotation below 1 mrad.
        cos_angle = (np.trace(site_rotation.T @ expected[:3, :3]) - 1) / 2
        assert math.acos(min(1.0, cos_angle)) < 1e-3


def test_joint_limits_and_table_top_are_as_published() -> None:
    model = build_panda_model()
    np.testing.assert_allclose(model.jnt_range[:, 0], Q_MIN)
    np.testing.assert_allclose(model.jnt_range[:, 1], Q_MAX)
    table = model.geom("table")
    assert table.pos[2] + table.size[2] == pytest.approx(0.0)


def test_jacobian_matches_finite_differences_of_dh() -> None:
    world = PandaKinematics(build_panda_model())
    for q in random_configurations(20, seed=1):
        world.set_configuration(q)
        np.testing.assert_allclose(world.jacobian(), dh_jacobian(q), atol=1e-6)


def test_reward_is_manipulability_of_the_dh_jacobian() -> None:
    # Goals far out of reach: the reward is the manipulability at every step.
    env = make_env("panda", batch_size=[4], goal_region={"x": [3.0, 3.0], "y": [3.0, 3.0], "z": [3.0, 3.0]})
    env.set_seed(3)
    td = env.reset()
    td["action"] = torch.zeros(4, 7)
    out = env.step(td)["next"]
    for i in range(4):
        q = out["sensors", "qpos"][i].double().numpy()
        expected = dh_manipulability(q)
        assert out["reward"][i, 0].item() == pytest.approx(expected, rel=1e-4)
        assert out["manipulability"][i, 0].item() == pytest.approx(expected, rel=1e-4)


@pytest.mark.parametrize("weight", [0.0, 10.0])
def test_reward_at_the_goal_is_one_plus_weighted_manipulability(weight: float) -> None:
    # Start at the ready pose (spread 1 mrad) with the goal on its flange: inside the threshold.
    ready_flange = dh_flange(np.array([0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4]))[:3, 3]
    region = {axis: [float(v), float(v)] for axis, v in zip("xyz", ready_flange)}
    env = make_env("panda", batch_size=[2], goal_region=region, init_spread=1e-3, goal_manipulability_weight=weight)
    env.set_seed(5)
    td = env.reset()
    td["action"] = torch.zeros(2, 7)
    out = env.step(td)["next"]
    for i in range(2):
        q = out["sensors", "qpos"][i].double().numpy()
        assert np.linalg.norm(dh_flange(q)[:3, 3] - ready_flange) < 0.05
        expected = 1.0 + weight * dh_manipulability(q)
        assert out["goal_reached"][i, 0].item()
        assert out["reward"][i, 0].item() == pytest.approx(expected, rel=1e-5)


def test_observation_layout_and_flange_position() -> None:
    env = make_env("panda", batch_size=[3])
    env.set_seed(4)
    td = env.reset()
    td["action"] = torch.full((3, 7), 0.3)
    out = env.step(td)["next"]
    obs = out["observation"]
    q, qdot = out["sensors", "qpos"], out["sensors", "qvel"]
    for i in range(3):
        flange = dh_flange(q[i].double().numpy())[:3, 3]
        np.testing.assert_allclose(obs[i, 14:17].numpy(), out["sensors", "goal_pos"][i].numpy() - flange, atol=1e-5)
        np.testing.assert_allclose(obs[i, 17:20].numpy(), flange, atol=1e-5)
    torch.testing.assert_close(obs[:, :7], q)
    torch.testing.assert_close(obs[:, 7:14], qdot)
    limits = torch.tensor([2.175] * 4 + [2.61] * 3)
    torch.testing.assert_close(qdot, (0.3 * limits).expand(3, 7))


def _capsule_points(model: mujoco.MjModel, data: mujoco.MjData, geom: int, samples: int = 201) -> np.ndarray:
    """Points along a capsule's core segment, in the world frame."""
    axis = data.geom_xmat[geom].reshape(3, 3)[:, 2]
    t = np.linspace(-1.0, 1.0, samples)[:, None] * model.geom_size[geom, 1]
    return data.geom_xpos[geom] + t * axis


def _signed_distance(model: mujoco.MjModel, data: mujoco.MjData, g1: int, g2: int) -> float:
    """Surface distance of two geoms (negative: they overlap), computed here from the geometry alone.

    Capsules: the closest distance of their core segments minus both radii. The
    table (a box): the box's signed distance function at 201 points of the
    capsule's core segment (sampling error below 1 mm), minus its radius.
    """
    table = [g for g in (g1, g2) if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX]
    if table:
        (box,) = table
        (capsule,) = [g for g in (g1, g2) if g != box]
        points = _capsule_points(model, data, capsule)
        local = (points - data.geom_xpos[box]) @ data.geom_xmat[box].reshape(3, 3)
        excess = np.abs(local) - model.geom_size[box]
        sdf = np.linalg.norm(np.maximum(excess, 0.0), axis=-1) + np.minimum(excess.max(-1), 0.0)
        return float(sdf.min() - model.geom_size[capsule, 0])
    (p1, q1), (p2, q2) = (_capsule_points(model, data, g, samples=2) for g in (g1, g2))
    return _segment_distance(p1, q1, p2, q2) - model.geom_size[g1, 0] - model.geom_size[g2, 0]


def _segment_distance(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray) -> float:
    """Closest distance of segments p1-q1 and p2-q2 (Ericson, Real-Time Collision Detection, 5.1.9)."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, f, c, b = d1 @ d1, d2 @ d2, d2 @ r, d1 @ r, d1 @ d2
    denom = a * e - b * b
    s = float(np.clip((b * f - c * e) / denom, 0.0, 1.0)) if denom > 1e-12 else 0.0
    t = (b * s + f) / e
    if t < 0.0:
        t, s = 0.0, float(np.clip(-c / a, 0.0, 1.0))
    elif t > 1.0:
        t, s = 1.0, float(np.clip((b - c) / a, 0.0, 1.0))
    return float(np.linalg.norm(p1 + d1 * s - (p2 + d2 * t)))


def test_mujoco_contacts_skip_adjacent_links() -> None:
    """MuJoCo reports a contact for exactly the overlapping geom pairs of non-adjacent bodies.

    The configurations are drawn so that contacts do happen (with the table and
    between links), and adjacent links' capsules do overlap at their joints, so
    that both halves of the rule are exercised.
    """
    model = build_panda_model()
    data = mujoco.MjData(model)
    parent = model.body_parentid
    body = model.geom_bodyid
    pairs = [(g1, g2) for g1 in range(model.ngeom) for g2 in range(g1 + 1, model.ngeom) if body[g1] != body[g2]]
    counts = {"table": 0, "self": 0, "adjacent_overlap": 0}
    rng = np.random.default_rng(5)
    for q in rng.uniform(Q_MIN, Q_MAX, size=(300, 7)):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_collision(model, data)
        reported = {tuple(sorted((data.contact[k].geom1, data.contact[k].geom2))) for k in range(data.ncon)}
        for g1, g2 in pairs:
            distance = _signed_distance(model, data, g1, g2)
            if abs(distance) < 3e-3:  # within the sampling error: either answer is right
                continue
            b1, b2 = sorted((body[g1], body[g2]))
            adjacent = parent[b2] == b1  # a link and its parent (link0 and the world's table included)
            if distance < 0 and adjacent:
                counts["adjacent_overlap"] += 1
            elif distance < 0:
                counts["table" if b1 == 0 else "self"] += 1
            expected = distance < 0 and not adjacent
            assert ((g1, g2) in reported) == expected, (model.geom(g1).name, model.geom(g2).name, distance, q)
    # Not vacuous: each kind occurred (counts over 300 configurations, seed 5).
    assert counts["table"] > 10 and counts["self"] > 10 and counts["adjacent_overlap"] > 100, counts