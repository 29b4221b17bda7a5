"""The Panda priors: RRMC through mink and the null-space manipulability maximiser."""

from __future__ import annotations

import math

import mink
import numpy as np
import pytest
import torch
from tensordict import TensorDict

from bcf_trl.core.exceptions import ConfigError
from bcf_trl.envs import make_env
from bcf_trl.priors import ControlPrior, make_controller, split_controller_output
from bcf_trl.priors.manipulation import ManipulabilityController, RRMCController, manipulability_gradient, servo_error

A = [0.0, 0.0, 0.0, 0.0825, -0.0825, 0.0, 0.088]
D = [0.333, 0.0, 0.316, 0.0, 0.384, 0.0, 0.0]
ALPHA = [0.0, -math.pi / 2, math.pi / 2, math.pi / 2, -math.pi / 2, math.pi / 2, math.pi / 2]
Q_MIN = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
Q_MAX = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
Q_READY = np.array([0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4])
TRAIN = {"x": [0.3, 0.6], "y": [-0.4, 0.4], "z": [0.15, 0.6]}
BEHIND = {"x": [-0.6, -0.3], "y": [-0.4, 0.4], "z": [0.15, 0.6]}


def dh_flange(q: np.ndarray) -> np.ndarray:
    """Flange pose by the modified-DH chain (independent of the package's model)."""
    pose = np.eye(4)
    for i in range(7):
        ca, sa, cq, sq = math.cos(ALPHA[i]), math.sin(ALPHA[i]), math.cos(q[i]), math.sin(q[i])
        pose = pose @ np.array(
            [[cq, -sq, 0, A[i]], [sq * ca, cq * ca, -sa, -sa * D[i]], [sq * sa, cq * sa, ca, ca * D[i]], [0, 0, 0, 1]]
        )
    return pose @ np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.107], [0, 0, 0, 1.0]])


def dh_jacobian(q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    jac = np.zeros((6, 7))
    rotation = dh_flange(q)[:3, :3]
    for i in range(7):
        step = np.zeros(7)
        step[i] = h
        plus, minus = dh_flange(q + step), dh_flange(q - step)
        jac[:3, i] = (plus[:3, 3] - minus[:3, 3]) / (2 * h)
        omega = (plus[:3, :3] - minus[:3, :3]) / (2 * h) @ rotation.T
        jac[3:, i] = [omega[2, 1], omega[0, 2], omega[1, 0]]
    return jac


def dh_frames_jacobian(q: np.ndarray) -> np.ndarray:
    """6x7 geometric Jacobian from the DH joint frames: (z_i x (p_e - p_i); z_i)."""
    pose, axes, origins = np.eye(4), [], []
    for i in range(7):
        ca, sa, cq, sq = math.cos(ALPHA[i]), math.sin(ALPHA[i]), math.cos(q[i]), math.sin(q[i])
        pose = pose @ np.array(
            [[cq, -sq, 0, A[i]], [sq * ca, cq * ca, -sa, -sa * D[i]], [sq * sa, cq * sa, ca, ca * D[i]], [0, 0, 0, 1]]
        )
        axes.append(pose[:3, 2])
        origins.append(pose[:3, 3])
    flange = (pose @ np.array([0, 0, 0.107, 1.0]))[:3]
    return np.array([np.concatenate([np.cross(z, flange - p), z]) for z, p in zip(axes, origins)]).T


def dh_manipulability(q: np.ndarray) -> float:
    jac = dh_frames_jacobian(q)
    return math.sqrt(np.linalg.det(jac @ jac.T))


def _sensors(q: np.ndarray, goal: np.ndarray) -> TensorDict:
    q_t = torch.as_tensor(q, dtype=torch.float32)
    return TensorDict(
        {("sensors", "qpos"): q_t, ("sensors", "goal_pos"): torch.as_tensor(goal, dtype=torch.float32)},
        batch_size=q_t.shape[:-1],
    )


@pytest.fixture(scope="module")
def env():
    return make_env("panda")


def test_manipulability_gradient_matches_finite_differences() -> None:
    rng = np.random.default_rng(0)
    for q in rng.uniform(Q_MIN + 0.1, Q_MAX - 0.1, size=(10, 7)):
        # The two independent Jacobians agree; the gradient is checked by central differences.
        np.testing.assert_allclose(dh_frames_jacobian(q), dh_jacobian(q), atol=1e-6)
        m, grad = manipulability_gradient(dh_frames_jacobian(q)[None])
        assert m[0] == pytest.approx(dh_manipulability(q), rel=1e-9)
        h = 1e-6
        numeric = [(dh_manipulability(q + h * e) - dh_manipulability(q - h * e)) / (2 * h) for e in np.eye(7)]
        np.testing.assert_allclose(grad[0], numeric, atol=1e-8)


def test_servo_error_is_the_straight_line_unless_it_cuts_the_base() -> None:
    ee = np.array([[0.4, 0.1, 0.3], [0.4, 0.0, 0.3]])
    goal = np.array([[0.5, -0.2, 0.4], [-0.4, 0.0, 0.3]])
    error = servo_error(ee, goal, keepout_radius=0.25)
    np.testing.assert_allclose(error[0], goal[0] - ee[0])
    # Straight through the base axis: the arc goes round it, horizontally tangent at the flange.
    assert error[1, 0] == pytest.approx(0.0)
    assert abs(error[1, 1]) == pytest.approx(0.4 * math.pi)
    np.testing.assert_allclose(servo_error(ee, goal, keepout_radius=0.0), goal - ee)


def test_rrmc_moves_the_flange_toward_the_goal_at_the_capped_speed(env) -> None:
    controller = make_controller("rrmc", env)
    rng = np.random.default_rng(1)
    q = np.clip(Q_READY + rng.uniform(-0.5, 0.5, size=(6, 7)), Q_MIN + 0.1, Q_MAX - 0.1)
    flange = np.stack([dh_flange(qi)[:3, 3] for qi in q])
    offsets = rng.normal(size=(6, 3))
    distance = np.array([0.02, 0.05, 0.1, 0.3, 0.5, 0.2])[:, None]  # m
    goal = flange + distance * offsets / np.linalg.norm(offsets, axis=-1, keepdims=True)
    goal[:, 0] = np.maximum(goal[:, 0], 0.3)  # stay in front: the straight-line case
    action, info = controller(_sensors(q, goal))
    assert not info["no_solution"].any()
    qdot = action.double().numpy() * env.velocity_scale
    for i in range(6):
        velocity = dh_jacobian(q[i])[:3] @ qdot[i]
        error = goal[i] - flange[i]
        expected = min(2.0 * np.linalg.norm(error), 0.25)
        assert np.linalg.norm(velocity) == pytest.approx(expected, rel=0.03)
        assert velocity @ error / (np.linalg.norm(velocity) * np.linalg.norm(error)) > 0.999


def test_rrmc_reports_no_solution_with_zero_velocity(env) -> None:
    controller = make_controller("rrmc", env)
    q = np.array([Q_READY, Q_READY])
    q[1, 0] = Q_MAX[0] + 0.5  # so far past the limit that no velocity within bounds gets back in time
    action, info = controller(_sensors(q, np.array([[0.5, 0.0, 0.4]] * 2)))
    assert info["no_solution"].tolist() == [False, True]
    assert (action[1] == 0).all() and action[0].abs().sum() > 0


def test_mmc_tracks_the_same_flange_velocity_and_climbs_manipulability(env) -> None:
    rng = np.random.default_rng(2)
    q = np.clip(Q_READY + rng.uniform(-0.6, 0.6, size=(5, 7)), Q_MIN + 0.3, Q_MAX - 0.3)
    goal = np.array([[0.45, 0.1, 0.35]] * 5)
    plain = ManipulabilityController.from_env(env, manipulability_gain=0.0, joint_limit_gain=0.0)
    full = ManipulabilityController.from_env(env, joint_limit_gain=0.0)
    qdot_plain = plain.joint_velocity(q, goal)
    qdot_full = full.joint_velocity(q, goal)
    for i in range(5):
        jac = dh_jacobian(q[i])
        # The secondary task lives in the position null space: same flange velocity ...
        np.testing.assert_allclose(jac[:3] @ qdot_full[i], jac[:3] @ qdot_plain[i], atol=2e-3)
        # ... and the extra joint motion increases the manipulability.
        h = 1e-3
        delta = (qdot_full[i] - qdot_plain[i]) * h
        assert dh_manipulability(q[i] + delta) > dh_manipulability(q[i])


def test_control_prior_tiles_both_controllers(env) -> None:
    env4 = make_env("panda", batch_size=[4])
    env4.set_seed(3)
    td = env4.reset()
    for name, cls in (("rrmc", RRMCController), ("mmc", ManipulabilityController)):
        controller = make_controller(name, env4)
        assert isinstance(controller, cls)
        prior = ControlPrior(controller, sigma_d=0.5, sigma_model=0.01, num_samples=8)
        out = prior(td.clone())
        assert out["prior_loc"].shape == (4, 7)
        assert torch.isfinite(out["prior_loc"]).all() and (out["prior_loc"].abs() <= 1).all()
        assert (out["prior_scale"] >= 0.5).all()
        action, _ = split_controller_output(controller(td))
        assert action.shape == (4, 7) and action.dtype == torch.float32


@pytest.mark.parametrize("name", ["rrmc", "mmc"])
def test_actions_are_finite_and_bounded_anywhere(env, name: str) -> None:
    # Whole joint range (limits included), goals near, far and unreachable.
    rng = np.random.default_rng(4)
    q = rng.uniform(Q_MIN, Q_MAX, size=(64, 7))
    q[:8] = np.where(rng.random((8, 7)) < 0.5, Q_MIN, Q_MAX)
    goal = rng.uniform(-2.0, 2.0, size=(64, 3))
    action, _ = split_controller_output(make_controller(name, env)(_sensors(q, goal)))
    assert action.shape == (64, 7) and torch.isfinite(action).all() and (action.abs() <= 1).all()


@pytest.mark.parametrize(
    ("name", "options", "field"),
    [
        ("rrmc", {"gain": 0.0}, "gain"),
        ("rrmc", {"solver": "no-such-solver"}, "solver"),
        ("rrmc", {"noise_keys": ["laser"]}, "noise_keys"),
        ("mmc", {"max_ee_speed": -1.0}, "max_ee_speed"),
        ("mmc", {"manipulability_gain": "big"}, "manipulability_gain"),
        ("mmc", {"keepout_radius": -0.1}, "keepout_radius"),
    ],
)
def test_bad_controller_options_name_the_field(env, name: str, options: dict, field: str) -> None:
    with pytest.raises(ConfigError, match=field):
        make_controller(name, env, **options)


def test_priors_refuse_the_navigation_env() -> None:
    with pytest.raises(ConfigError, match="prior"):
        make_controller("rrmc", type("Nav", (), {"env_name": "nav"})())


def _prior_only(name: str, region: dict, episodes: int, seed: int) -> dict:
    env = make_env("panda", batch_size=[episodes], goal_region=region)
    env.set_seed(seed)
    controller = make_controller(name, env)

    def policy(td):
        return td.set("action", split_controller_output(controller(td))[0])

    with torch.no_grad():
        rollout = env.rollout(env.max_episode_steps, policy, break_when_any_done=False)
    return env.summarize(env.episode_metrics(rollout))


@pytest.mark.parametrize("region", [TRAIN, BEHIND], ids=["training-region", "behind-the-robot"])
def test_prior_only_success_and_manipulability(region: dict) -> None:
    rrmc = _prior_only("rrmc", region, episodes=8, seed=11)
    mmc = _prior_only("mmc", region, episodes=8, seed=11)
    assert rrmc["success_rate"] >= 0.95
    assert mmc["success_rate"] >= rrmc["success_rate"]
    assert mmc["manipulability_mean"] > rrmc["manipulability_mean"]
    assert rrmc["collision_rate"] == 0.0 and rrmc["joint_limit_rate"] == 0.0


def test_rrmc_closed_form_equals_minks_qp_per_sample(env) -> None:
    """The batched closed form gives mink's QP answer, sample by sample, including where a limit is active."""
    rng = np.random.default_rng(5)
    # Tiled configurations (the Monte-Carlo prior's case), free ones, and ones with the
    # base joint just inside its limit margin asked to turn further (an active limit).
    shared = np.repeat(np.clip(Q_READY + rng.uniform(-0.5, 0.5, 7), Q_MIN + 0.2, Q_MAX - 0.2)[None], 16, 0)
    free = np.clip(Q_READY + rng.uniform(-0.8, 0.8, size=(16, 7)), Q_MIN + 0.1, Q_MAX - 0.1)
    at_limit = Q_READY + rng.uniform(-0.2, 0.2, size=(16, 7))
    at_limit[:, 0] = Q_MAX[0] - 0.05 - rng.uniform(0.0, 0.005, 16)
    q = np.concatenate([shared, free, at_limit])
    flange = np.stack([dh_flange(qi)[:3, 3] for qi in q])
    goal = flange + rng.normal(scale=0.3, size=flange.shape)
    turn = 0.3  # rad about the base axis, in the direction of the base joint's upper limit
    rotation = np.array([[math.cos(turn), -math.sin(turn), 0.0], [math.sin(turn), math.cos(turn), 0.0], [0.0, 0.0, 1.0]])
    goal[32:] = flange[32:] @ rotation.T
    fast = RRMCController.from_env(env)
    reference = RRMCController.from_env(env, closed_form=False)
    qp_calls = []
    solve_qp = fast._solve_qp
    fast._solve_qp = lambda *args: qp_calls.append(1) or solve_qp(*args)
    qdot, no_solution = fast.joint_velocities(q, goal)
    expected = np.zeros_like(q)
    for k in range(len(q)):  # mink's own solve, one QP per sample, independent of the closed form
        reference.configuration.update(q[k])
        pose = reference.configuration.get_transform_frame_to_world(reference.task.frame_name, "site")
        error = servo_error(pose.translation()[None], goal[k][None], reference.keepout_radius)
        velocity = 2.0 * error[0]
        velocity *= min(1.0, 0.25 / max(np.linalg.norm(velocity), 1e-12))
        reference.task.set_target(mink.SE3.from_rotation_and_translation(pose.rotation(), pose.translation() + velocity * env.control_dt))
        expected[k] = mink.solve_ik(
            reference.configuration, [reference.task], env.control_dt, "daqp", damping=1e-4, limits=reference.limits
        )
    assert not no_solution.any()
    assert 0 < len(qp_calls) < len(q), "some samples must need the QP (an active limit), most must not"
    np.testing.assert_allclose(qdot, expected, atol=1e-6)
    # The public path (sensors in, actions out) agrees with the per-sample QP controller too.
    action, _ = fast(_sensors(q, goal))
    reference_action, _ = reference(_sensors(q, goal))
    np.testing.assert_allclose(action.numpy(), reference_action.numpy(), atol=1e-6)


def test_rrmc_closed_form_option_is_checked(env) -> None:
    with pytest.raises(ConfigError, match="^closed_form: "):
        RRMCController.from_env(env, closed_form="yes")


@pytest.mark.parametrize("name", ["rrmc", "mmc"])
def test_task_weights_are_the_flanges_squared_speed_per_unit_action(env, name: str) -> None:
    # w_j = ||dp/da_j||^2, from the independent DH chain by central differences, with a_j = qdot_j / scale_j.
    controller = make_controller(name, env)
    scale = np.asarray(env.velocity_scale, dtype=np.float64)
    rng = np.random.default_rng(4)
    q = rng.uniform(Q_MIN + 0.1, Q_MAX - 0.1, size=(5, 7))
    expected = np.stack([np.square(dh_jacobian(row)[:3]).sum(0) * scale**2 for row in q])
    np.testing.assert_allclose(controller.task_weights(q), expected, rtol=1e-5, atol=1e-9)
    sensed = controller.task_weight(_sensors(q, np.tile([0.45, 0.0, 0.4], (5, 1))))
    np.testing.assert_allclose(sensed.double().numpy(), expected, rtol=1e-5, atol=1e-7)


def test_task_share_is_the_share_of_the_flange_velocitys_variance(env) -> None:
    # Independent joint noise of variances v (policy) and s (prior) in action units moves the flange with
    # velocity J_p diag(scale) a: the share of the policy's in the two experts' summed E||v_ee||^2, by Monte Carlo.
    from bcf_trl.modules.fusion import reduce_share

    controller = make_controller("rrmc", env)
    scale = np.asarray(env.velocity_scale, dtype=np.float64)
    jac = dh_jacobian(Q_READY)[:3] * scale[None]
    rng = np.random.default_rng(5)
    policy_var = rng.uniform(0.01, 2.0, 7)
    prior_var = np.full(7, 0.25)
    draws = 400_000
    ee_policy = (rng.standard_normal((draws, 7)) * np.sqrt(policy_var)) @ jac.T
    ee_prior = (rng.standard_normal((draws, 7)) * np.sqrt(prior_var)) @ jac.T
    p, r = np.square(ee_policy).sum(-1).mean(), np.square(ee_prior).sum(-1).mean()
    weights = torch.as_tensor(controller.task_weights(Q_READY[None]))
    pv, qv = torch.as_tensor(policy_var)[None], torch.as_tensor(prior_var)[None]
    share = reduce_share(pv / (pv + qv), pv, qv, "task", weights)
    assert share.shape == (1, 7) and torch.all(share == share[0, 0])
    assert float(share[0, 0]) == pytest.approx(p / (p + r), rel=5e-3)
