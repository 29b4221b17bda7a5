"""Deployment: a trained checkpoint acts like the BCF policy, from numpy sensors alone."""

from __future__ import annotations

import copy
import os
import math
import shutil

import numpy as np
import pytest
import torch
from conftest import compose_config
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from bcf_trl.algorithms.agent import make_agent
from bcf_trl.config.compose import compose_config as compose_recipe_config
from bcf_trl.config.task_env import make_task_env
from bcf_trl.core.checkpoint import load_checkpoint, read_file
from bcf_trl.core.exceptions import CheckpointError, ConfigError
from bcf_trl.deploy import DeployedBCF, frame_sensors, load
from bcf_trl.modules.ensemble import EnsembleActor, make_actor_network
from bcf_trl.modules.novelty import ObservationNovelty
from bcf_trl.modules.policy import DEPLOY_MODES, BCFPolicy
from bcf_trl.priors import ControlPrior, make_controller
from bcf_trl.reports.evaluate_cli import run_evaluation
from bcf_trl.trainers.training import Trainer
from conftest import CONFIG_DIR


def tiny_config(*overrides: str) -> dict:
    """The recipe's configuration, small enough to train in seconds."""
    return compose_config(
        "members=3",
        "mc_samples=8",
        "network.actor_hidden=[32,32]",
        "network.critic_hidden=[32,32]",
        "optim.batch_size=16",
        "optim.utd=0.5",
        "optim.warmup_frames=50",
        "buffer.size=1000",
        "collector.total_frames=150",
        "collector.frames_per_batch=50",
        "eval.every_frames=1000",
        "eval.episodes=1",
        "eval.seed=1",
        "eval.modes=[bcf]",
        "checkpoint_every=1000",
        "logger.backend=none",
        "logger.every_frames=50",
        "progress=false",
        "plot=false",
        *overrides,
    )


NAV_CONFIG = tiny_config("env=nav", "env.max_episode_steps=20", "prior=apf", "sigma_model={laser:0.05}")


@pytest.fixture(scope="module")
def nav_checkpoint(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("deploy_nav")
    Trainer(copy.deepcopy(NAV_CONFIG), run_dir).train()
    return run_dir / "checkpoint.pt"


@pytest.fixture(scope="module")
def reference(nav_checkpoint):
    """The checkpoint's BCF policy and env, rebuilt through the training code path."""
    state = load_checkpoint(nav_checkpoint)
    env = make_task_env(state["config"], 1)
    agent = make_agent(state["config"], env)
    agent.load_state_dict(state["agent"])
    return agent.policy, env


def nav_frames(env, steps: int = 6, seed: int = 3) -> list[TensorDict]:
    """Unbatched tensordicts the env produced along a short random-action episode."""
    env.set_seed(seed)
    td = env.reset()
    frames = [td[0].clone()]
    generator = torch.Generator().manual_seed(seed)
    for _ in range(steps - 1):
        td["action"] = torch.rand(1, 2, generator=generator) * 2 - 1
        td = env.step(td)["next"].exclude("reward")
        frames.append(td[0].clone())
    return frames


def policy_output(policy, frame: TensorDict, mode: str, seed: int = 0) -> TensorDict:
    """The BCF policy's deterministic output, with the prior noise drawn from ``seed``."""
    policy.prior.generator = torch.Generator().manual_seed(seed)
    previous = policy.mode
    policy.mode = mode
    try:
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            return policy(frame.select("observation", "sensors").clone())
    finally:
        policy.mode = previous
        policy.prior.generator = None


@pytest.mark.parametrize("mode", ["bcf", "policy", "prior"])
def test_act_equals_the_bcf_policy(nav_checkpoint, reference, mode):
    policy, env = reference
    deployed = load(nav_checkpoint)
    for frame in nav_frames(env):
        action, info = deployed.act(frame_sensors(frame), mode)
        expected = policy_output(policy, frame, mode)
        assert action.dtype == np.float32 and action.shape == (2,)
        np.testing.assert_allclose(action, expected["action"].numpy(), atol=1e-6)
        assert info["fallback"] is False
        if mode != "prior":
            for key in ("policy_loc", "policy_scale", "prior_loc", "prior_scale", "prior_presquash_loc", "prior_presquash_scale"):
                np.testing.assert_allclose(info[key], expected[key].numpy(), rtol=1e-5, atol=1e-6, err_msg=key)
        if mode == "bcf":
            for key in ("loc", "scale", "prior_share"):
                np.testing.assert_allclose(info[key], expected[key].numpy(), rtol=1e-5, atol=1e-6, err_msg=key)


def test_act_equals_one_bcf_step_computed_by_hand(nav_checkpoint, reference, tmp_path):
    """One step from BCF's definition in float64, apart from the policy classes: each member's Gaussian (the actor
    network's outputs), their moment-matched mixture, the prior's Gaussian (a noiseless Monte-Carlo prior,
    sigma_model = 0: the controller's action, atanh of it clipped, std sigma_d), their product, tanh."""
    state = read_file(nav_checkpoint)
    state["config"]["sigma_model"] = 0.0
    state["config"]["prior"]["sigma_model"] = 0.0
    noiseless = tmp_path / "noiseless.pt"
    torch.save(state, noiseless)
    deployed = load(noiseless)
    policy, env = reference
    network, members = policy.ensemble_actor.actor_network, policy.ensemble_actor.members
    controller = make_controller("apf", env, **dict(state["config"]["prior"].get("options") or {}))
    sigma_d, clip = float(state["config"]["sigma_d"]), 1.0 - 1e-3  # the prior's std floor; fusion.PRIOR_ACTION_CLIP
    for frame in nav_frames(env):
        sensors = frame_sensors(frame)
        with torch.no_grad():
            obs = torch.as_tensor(sensors["observation"]).reshape(1, 1, -1).expand(members, 1, -1)
            locs, scales = (t[:, 0].double().numpy() for t in network(obs))  # [M, act] each
            prior_action = controller(frame.select(*controller.in_keys).unsqueeze(0))
            prior_action = (prior_action[0] if isinstance(prior_action, tuple) else prior_action)[0].double().numpy()
        mu_p = locs.mean(0)
        var_p = (scales**2 + locs**2).mean(0) - mu_p**2
        mu_q, var_q = np.arctanh(np.clip(prior_action, -clip, clip)), np.full_like(mu_p, sigma_d**2)
        var = 1.0 / (1.0 / var_p + 1.0 / var_q)
        fused = var * (mu_p / var_p + mu_q / var_q)
        expected = {"bcf": np.tanh(fused), "policy": np.tanh(mu_p), "prior": np.clip(prior_action, -1.0, 1.0)}
        for mode, action in expected.items():
            got, info = deployed.act(sensors, mode)
            np.testing.assert_allclose(got, action, rtol=1e-5, atol=1e-6, err_msg=mode)
        np.testing.assert_allclose(info["policy_scale"], np.sqrt(var_p), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(info["prior_share"], var / var_q, rtol=1e-5, atol=1e-6)


def test_info_holds_the_product_of_the_two_gaussians(nav_checkpoint, reference):
    deployed = load(nav_checkpoint)
    for frame in nav_frames(reference[1], steps=3):
        _, info = deployed.act(frame_sensors(frame))
        mu_p, s_p = info["policy_loc"].astype(np.float64), info["policy_scale"].astype(np.float64)
        mu_q = info["prior_presquash_loc"].astype(np.float64)
        s_q = info["prior_presquash_scale"].astype(np.float64)
        var = 1.0 / (1.0 / s_p**2 + 1.0 / s_q**2)
        np.testing.assert_allclose(info["scale"], np.sqrt(var), rtol=1e-5)
        np.testing.assert_allclose(info["loc"], var * (mu_p / s_p**2 + mu_q / s_q**2), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(info["prior_share"], var / s_q**2, rtol=1e-5)


def test_prior_mode_is_the_controller_on_clean_sensors(nav_checkpoint, reference):
    _, env = reference
    controller = make_controller("apf", env)
    deployed = load(nav_checkpoint)
    for frame in nav_frames(env):
        action, _ = deployed.act(frame_sensors(frame), "prior")
        expected = controller(frame.select(*controller.in_keys))
        np.testing.assert_allclose(action, expected.numpy(), atol=1e-7)


class Squash:
    """A controller whose action moves with its (noisy) sensor: tanh(x)."""

    in_keys = [("sensors", "x")]
    noise_keys = [("sensors", "x")]
    action_dim = 2

    def __call__(self, td):
        return torch.tanh(td["sensors", "x"])


def squash_deployment(seed):
    network = make_actor_network(2, 4, 2, (8,))
    policy = BCFPolicy(EnsembleActor(network, 2), ControlPrior(Squash(), sigma_d=0.01, sigma_model=0.3, num_samples=16))
    return DeployedBCF(policy, {"observation": (4,), "x": (2,)}, seed=seed)


def test_act_is_a_pure_function_of_its_input():
    torch.manual_seed(0)
    deployed = squash_deployment(seed=7)
    x = np.array([0.2, -0.5], dtype=np.float32)
    sensors = {"observation": np.zeros(4, dtype=np.float32), "x": x}
    first = deployed.act(sensors)
    deployed.act({**sensors, "x": np.array([1.0, 1.0], dtype=np.float32)})
    again = deployed.act(sensors)
    np.testing.assert_array_equal(first[0], again[0])
    # The Monte-Carlo statistics, computed here from the same seeded draws.
    noise = torch.randn(16, 2, generator=torch.Generator().manual_seed(7)).numpy().astype(np.float64)
    samples = np.tanh(x.astype(np.float64) + 0.3 * noise)
    np.testing.assert_allclose(first[1]["prior_loc"], samples.mean(0), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(first[1]["prior_scale"], samples.std(0), rtol=1e-4)
    # seed=None: fresh noise, so the estimate changes from call to call.
    fresh = squash_deployment(seed=None)
    assert len({tuple(fresh.act(sensors)[1]["prior_loc"]) for _ in range(4)}) == 4


def test_broken_ensemble_falls_back_to_the_prior(nav_checkpoint, reference):
    frame = nav_frames(reference[1], steps=1)[0]
    deployed = load(nav_checkpoint)
    sensors = frame_sensors(frame)
    sensors["observation"] = np.full(19, np.nan, dtype=np.float32)
    for mode in ("bcf", "policy"):
        action, info = deployed.act(sensors, mode)
        assert info["fallback"] is True
        prior = np.clip(info["prior_loc"], -(1 - 1e-3), 1 - 1e-3)
        np.testing.assert_allclose(action, prior, atol=1e-5)


def test_actions_stay_finite_and_bounded_on_extreme_input(nav_checkpoint, reference):
    deployed = load(nav_checkpoint)
    rng = np.random.default_rng(0)
    template = frame_sensors(nav_frames(reference[1], steps=1)[0])
    for scale in (1.0, 1e3, 1e30):
        sensors = {
            **template,
            "observation": (rng.standard_normal(19) * scale).astype(np.float32),
            "laser": rng.uniform(0.0, 1.5, 60).astype(np.float32),
            "goal_polar": np.array([rng.uniform(0, 10), rng.uniform(-math.pi, math.pi)], dtype=np.float32),
        }
        for mode in ("bcf", "policy", "prior"):
            action, _ = deployed.act(sensors, mode)
            assert np.isfinite(action).all() and np.abs(action).max() <= 1.0


def test_bad_input_is_named(nav_checkpoint, reference):
    deployed = load(nav_checkpoint)
    good = frame_sensors(nav_frames(reference[1], steps=1)[0])
    with pytest.raises(ConfigError, match="mode"):
        deployed.act(good, "fused")
    with pytest.raises(ConfigError, match="laser"):
        deployed.act({k: v for k, v in good.items() if k != "laser"})
    with pytest.raises(ConfigError, match=r"goal_polar.*\(2,\)"):
        deployed.act({**good, "goal_polar": np.zeros(3)})
    with pytest.raises(ConfigError, match="lidar"):
        deployed.act({**good, "lidar": np.zeros(60)})
    with pytest.raises(ConfigError, match="observation"):
        deployed.act({**good, "observation": np.zeros(20)})
    with pytest.raises(ConfigError, match="env_options.name"):
        load(nav_checkpoint, env_options={"name": "panda"})
    with pytest.raises(ConfigError, match="seed"):
        load(nav_checkpoint, seed=-1)
    with pytest.raises(CheckpointError, match="no such file"):
        load(nav_checkpoint.parent / "missing.pt")


def test_env_options_reach_the_controller(nav_checkpoint, reference):
    """A deployment laser with another beam count changes the accepted laser shape."""
    deployed = load(nav_checkpoint, env_options={"laser_beams": 30})
    frame = frame_sensors(nav_frames(reference[1], steps=1)[0])
    with pytest.raises(ConfigError, match=r"laser.*\(30,\)"):
        deployed.act(frame)
    action, _ = deployed.act({**frame, "laser": frame["laser"][::2]})
    assert np.isfinite(action).all()


def test_a_deployment_sigma_d_acts_like_a_checkpoint_trained_with_it(nav_checkpoint, reference, tmp_path):
    """deploy.load(sigma_d=s) and evaluate's deploy_sigma_d=s act exactly as the same weights with s written into the
    checkpoint's configuration; the prior's pre-squash std is floored at s (atanh_mean uses the floor as is)."""
    state = read_file(nav_checkpoint)
    state["config"]["sigma_d"] = 0.05
    state["config"]["prior"]["sigma_d"] = 0.05
    edited = tmp_path / "edited.pt"
    torch.save(state, edited)
    overridden, rewritten = load(nav_checkpoint, sigma_d=0.05), load(edited)
    for frame in nav_frames(reference[1]):
        sensors = frame_sensors(frame)
        for mode in DEPLOY_MODES:
            assert np.array_equal(overridden.act(sensors, mode)[0], rewritten.act(sensors, mode)[0]), mode
        info = overridden.act(sensors)[1]
        assert np.all(info["prior_presquash_scale"] >= 0.05 - 1e-7)
    # The default is the checkpoint's own 0.5: a different, broader prior.
    info = load(nav_checkpoint).act(frame_sensors(nav_frames(reference[1])[0]))[1]
    assert np.all(info["prior_presquash_scale"] >= 0.5 - 1e-6)
    results = []
    for path, extra in ((nav_checkpoint, ["deploy_sigma_d=0.05"]), (edited, [])):
        cfg = compose_recipe_config(CONFIG_DIR, "evaluate", ["env=nav", f"checkpoint={path}", "episodes=2", "seed=0", "modes=[bcf]",
                                                             "env.max_episode_steps=20", *extra])
        results.append(run_evaluation(cfg, tmp_path / path.stem)["modes"])
    assert results[0] == results[1]
    with pytest.raises(ConfigError, match="^sigma_d: every value must be > 0"):
        load(nav_checkpoint, sigma_d=0.0)


def test_panda_from_agent_matches_the_policy():
    """The Panda task: 20-D observation, joint sensors, and the IK prior's diagnostics."""
    cfg = tiny_config("env=panda", "env.max_episode_steps=5", "prior=rrmc", "sigma_model=0.01")
    cfg["mc_samples"] = 4
    torch.manual_seed(0)
    env = make_task_env(cfg, 1)
    agent = make_agent(cfg, env)
    deployed = DeployedBCF.from_agent(agent, env)
    env.set_seed(0)
    frame = env.reset()[0]
    sensors = frame_sensors(frame)
    assert set(deployed.required) == {"observation", "qpos", "goal_pos"}
    for mode in ("bcf", "policy", "prior"):
        action, info = deployed.act(sensors, mode)
        expected = policy_output(agent.policy, frame, mode)
        assert action.shape == (7,)
        np.testing.assert_allclose(action, expected["action"].numpy(), atol=1e-6)
        assert info["prior_info"]["no_solution"].dtype == np.bool_


def test_from_agent_leaves_the_shared_prior_untouched():
    """Wrapping a training agent must not change the generator its collector samples with."""
    cfg = copy.deepcopy(NAV_CONFIG)
    env = make_task_env(cfg, 1)
    agent = make_agent(cfg, env)
    deployed = DeployedBCF.from_agent(agent, env)
    env.set_seed(0)
    deployed.act(frame_sensors(env.reset()[0]))
    assert agent.policy.prior.generator is None


@pytest.mark.skipif(
    not any(shutil.which(name) for name in ("g++", "c++", "clang++")),
    reason="torch.compile's CPU backend needs a C++ compiler",
)
def test_compiled_act_equals_eager_act_fallback_included(nav_checkpoint, reference):
    eager, compiled = load(nav_checkpoint), load(nav_checkpoint, compiled=True)
    frames = [frame_sensors(frame) for frame in nav_frames(reference[1])]
    broken = {**frames[0], "observation": np.full(19, np.nan, dtype=np.float32)}
    huge = {**frames[1], "observation": np.full(19, 1e30, dtype=np.float32)}
    # 1e-5, not bit equality: inductor's fused kernels (its own cos, atan2, softplus and
    # summation order) round differently from eager ATen, at float32 precision.
    for sensors in [*frames, broken, huge]:
        for mode in DEPLOY_MODES:
            expected, expected_info = eager.act(sensors, mode)
            action, info = compiled.act(sensors, mode)
            assert np.isfinite(action).all() and np.abs(action).max() <= 1.0
            np.testing.assert_allclose(action, expected, atol=1e-5)
            assert info["fallback"] == expected_info["fallback"]
            for key in ("policy_loc", "policy_scale", "prior_loc", "prior_scale", "loc", "scale", "prior_share"):
                np.testing.assert_allclose(info[key], expected_info[key], rtol=1e-5, atol=1e-5, err_msg=key)
    assert compiled.act(broken)[1]["fallback"] is True


@pytest.mark.skipif(
    not any(shutil.which(name) for name in ("g++", "c++", "clang++")),
    reason="torch.compile's CPU backend needs a C++ compiler",
)
def test_compiled_act_equals_eager_act_under_a_novelty_detector(nav_checkpoint, reference):
    # The detector's share reads the members' action moments (Gauss-Hermite constants) and the reference set.
    frames = [frame_sensors(frame) for frame in nav_frames(reference[1])]
    observations = torch.as_tensor(np.stack([f["observation"] for f in frames]))
    detector = ObservationNovelty(observations[:3] + 0.01 * torch.randn(3, 19, generator=torch.Generator().manual_seed(0)), [0.5, 5.0])
    eager, compiled = load(nav_checkpoint), load(nav_checkpoint)
    for deployed in (eager, compiled):
        policy = deployed._policy
        policy.set_deployment(policy.share_reduce, policy.ood_gate, None, detector)
    compiled = DeployedBCF(compiled._policy, compiled._shapes, compiled=True)
    shares = []
    for sensors in frames:
        expected, expected_info = eager.act(sensors)
        action, info = compiled.act(sensors)
        np.testing.assert_allclose(action, expected, atol=1e-5)
        np.testing.assert_allclose(info["prior_share"], expected_info["prior_share"], rtol=1e-5, atol=1e-5)
        shares.append(info["prior_share"])
    # Near the reference the share is the action disagreement's, not the product's the file fuses without it.
    assert not np.allclose(shares[0], load(nav_checkpoint).act(frames[0])[1]["prior_share"], atol=1e-3)


@pytest.mark.skipif(
    not any(shutil.which(name) for name in ("g++", "c++", "clang++")),
    reason="torch.compile's CPU backend needs a C++ compiler",
)
def test_two_compiled_steps_of_different_fusions_keep_their_own_graphs(nav_checkpoint, reference):
    # One process, one code object: the second step must not run the first one's graph.
    frames = [frame_sensors(frame) for frame in nav_frames(reference[1])][:3]
    product = load(nav_checkpoint, compiled=True)
    blend = load(nav_checkpoint)
    blend._policy.set_deployment("max", None, "blend")
    eager_blend = load(nav_checkpoint)
    eager_blend._policy.set_deployment("max", None, "blend")
    blend = DeployedBCF(blend._policy, blend._shapes, compiled=True)
    for sensors in frames:
        np.testing.assert_allclose(blend.act(sensors)[0], eager_blend.act(sensors)[0], atol=1e-5)
        np.testing.assert_allclose(product.act(sensors)[0], load(nav_checkpoint).act(sensors)[0], atol=1e-5)
    assert not np.allclose(blend.act(frames[0])[0], product.act(frames[0])[0], atol=1e-4)


def test_compiled_needs_a_torch_controller():
    """The Panda's RRMC prior solves a mink QP per sample: the step cannot be traced, and loading says so."""
    cfg = tiny_config("env=panda", "prior=rrmc")
    env = make_task_env(cfg, 1)
    agent = make_agent(cfg, env)
    with pytest.raises(ConfigError, match=r"^compiled: .*RRMCController"):
        DeployedBCF.from_agent(agent, env, compiled=True)


# ------------------------------------------------ evaluation under the training env
# Trained with two non-default env options: a slower robot (0.5 m/s by default) and 40-step episodes (500).
TRAINED_ENV = {"max_linear_velocity": 0.3, "max_episode_steps": 40}


def longest_path(max_linear_velocity: float) -> float:
    """The farthest a robot can drive in one episode of the trained length (control_dt = 0.1 s)."""
    return max_linear_velocity * 0.1 * TRAINED_ENV["max_episode_steps"] + 1e-6
EVAL_MODES = ("policy", "prior")


@pytest.fixture(scope="module")
def slow_checkpoint(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("deploy_slow")
    options = [f"env.{key}={value}" for key, value in TRAINED_ENV.items()]
    Trainer(tiny_config("env=nav", "prior=apf", "sigma_model={laser:0.05}", *options), run_dir).train()
    return run_dir / "checkpoint.pt"


def deployed_rows(checkpoint, episodes: int, seed: int, env_options=None) -> dict:
    """The DESIGN §4 rows of ``deploy.load``'s controller, stepped one numpy frame at a time by this test:
    the env built from the checkpoint's options (with ``env_options``), seeded as the evaluation seeds it."""
    robot = load(checkpoint, env_options=env_options)
    env_cfg = {**load_checkpoint(checkpoint)["config"]["env"], **(env_options or {})}
    env = make_task_env({"env": env_cfg}, episodes)
    rows = {}
    for mode in EVAL_MODES:
        env.set_seed(seed)
        td = env.reset()
        steps = []
        for _ in range(env.max_episode_steps):
            actions = [torch.from_numpy(robot.act(frame_sensors(td[i]), mode)[0]) for i in range(episodes)]
            td.set("action", torch.stack(actions))
            step, td = env.step_and_maybe_reset(td)
            steps.append(step)
        rows[mode] = env.summarize(env.episode_metrics(torch.stack(steps, dim=1).to_tensordict()))
    return rows


def evaluate_rows(checkpoint, tmp_path, *env_overrides: str) -> dict:
    overrides = ["env=nav", f"checkpoint={checkpoint}", "episodes=3", "seed=0", f"modes=[{','.join(EVAL_MODES)}]", *env_overrides]
    cfg = compose_recipe_config(CONFIG_DIR, "evaluate", overrides)
    return run_evaluation(cfg, tmp_path / "_".join(env_overrides or ["trained"]), overrides)


def assert_same_rows(evaluated: dict, deployed: dict) -> None:
    for mode in EVAL_MODES:
        for key, value in deployed[mode].items():
            assert evaluated[mode][key] == pytest.approx(value, abs=1e-6), (mode, key)


def test_evaluate_runs_under_the_checkpoints_env_like_deploy_load(slow_checkpoint, tmp_path, capsys):
    result = evaluate_rows(slow_checkpoint, tmp_path)
    assert result["env_changed"] == {} and "differ from training" not in capsys.readouterr().out
    rows = result["modes"]
    # 40 steps at 0.3 m/s at most: not the defaults' 500 steps at 0.5 m/s.
    assert all(rows[mode]["path_length_mean"] <= longest_path(0.3) for mode in EVAL_MODES)
    assert rows["prior"]["path_length_mean"] > 0.5 * longest_path(0.3)
    assert_same_rows(rows, deployed_rows(slow_checkpoint, episodes=3, seed=0))


def test_evaluate_applies_only_the_named_env_options_and_says_which_differ(slow_checkpoint, tmp_path, capsys):
    """The default speed named on the command line replaces the checkpoint's; the episode length stays the checkpoint's."""
    trained = evaluate_rows(slow_checkpoint, tmp_path)["modes"]
    capsys.readouterr()
    result = evaluate_rows(slow_checkpoint, tmp_path, "env.max_linear_velocity=0.5")
    printed = [line for line in capsys.readouterr().out.splitlines() if "differ from training" in line]
    assert printed == ["evaluate: env options that differ from training: env.max_linear_velocity=0.5 (trained at 0.3)"]
    assert result["env_changed"] == {"max_linear_velocity": {"trained": 0.3, "evaluated": 0.5}}
    rows = result["modes"]
    assert all(rows[mode]["path_length_mean"] <= longest_path(0.5) for mode in EVAL_MODES)
    assert rows["prior"]["path_length_mean"] > trained["prior"]["path_length_mean"]
    assert_same_rows(rows, deployed_rows(slow_checkpoint, episodes=3, seed=0, env_options={"max_linear_velocity": 0.5}))


def test_evaluate_recipe_reads_the_command_line_options(slow_checkpoint, tmp_path):
    """The recipe passes its command line: only the option named there differs, in one printed line and eval.json."""
    import json
    import subprocess
    import sys

    run_dir = tmp_path / "eval"
    proc = subprocess.run(
        [sys.executable, str(CONFIG_DIR.parent / "evaluate.py"), "env=nav", f"checkpoint={slow_checkpoint}", "episodes=1",
         "modes=[prior]", "env.laser_noise=0.0", f"hydra.run.dir={run_dir}"],
        capture_output=True, text=True, timeout=300, cwd=CONFIG_DIR.parents[1], env={**os.environ, "OMP_NUM_THREADS": "1"},
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "env options that differ from training: env.laser_noise=0.0 (trained at 0.01)" in proc.stdout
    assert json.loads((run_dir / "eval.json").read_text())["env_changed"] == {"laser_noise": {"trained": 0.01, "evaluated": 0.0}}
