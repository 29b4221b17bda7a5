"""The recipes end to end: training runs, resume after SIGKILL, evaluation, bad overrides."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from bcf_trl.core.checkpoint import read_file

REPO = Path(__file__).resolve().parents[1]
TRAIN = REPO / "recipes" / "bcf_sac.py"
EXPORT = REPO / "recipes" / "export.py"
EVALUATE = REPO / "recipes" / "evaluate.py"
# The default configuration's runs: past the 1000-frame warm-up, so that 200 full-size updates of
# every loss run; no more, for CI's time.
DEFAULT_RUN_FRAMES = 1200
RUN_FILES = ("config.yaml", "metrics.csv", "learning_curve.png", "checkpoint.pt", "eval.json")
NAV_KEYS = {"success_rate", "spl", "steps_mean", "steps_std", "collision_rate"}
PANDA_KEYS = {"success_rate", "manipulability_mean", "final_manipulability_mean", "collision_rate", "joint_limit_rate"}

# Small networks and evaluations keep each run to seconds; the defaults are exercised by the DEFAULT_RUN_FRAMES runs.
TINY = [
    "members=2",
    "network.actor_hidden=[32,32]",
    "network.critic_hidden=[32,32]",
    "mc_samples=8",
    "optim.batch_size=32",
    "optim.warmup_frames=100",
    "optim.utd=0.5",
    "collector.frames_per_batch=50",
    "eval.episodes=2",
    "eval.every_frames=100000",
    "logger.every_frames=50",
    "progress=false",
]


def run(script: Path, *overrides: str, timeout: float = 600, check: bool = True) -> subprocess.CompletedProcess:
    env = {**os.environ, "HYDRA_FULL_ERROR": "0"}
    proc = subprocess.run(
        [sys.executable, str(script), *overrides], capture_output=True, text=True, timeout=timeout, cwd=REPO, env=env
    )
    if check and proc.returncode != 0:
        raise AssertionError(f"{script.name} {overrides} failed:\n{proc.stderr[-3000:]}")
    return proc


def last_json(stdout: str) -> dict:
    return json.loads(stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def nav_run(tmp_path_factory) -> Path:
    """The default configuration, DEFAULT_RUN_FRAMES frames."""
    run_dir = tmp_path_factory.mktemp("nav_run")
    run(TRAIN, "env=nav", f"collector.total_frames={DEFAULT_RUN_FRAMES}", f"hydra.run.dir={run_dir}", "progress=false")
    return run_dir


@pytest.fixture(scope="module")
def panda_run(tmp_path_factory) -> Path:
    run_dir = tmp_path_factory.mktemp("panda_run")
    run(TRAIN, "env=panda", f"collector.total_frames={DEFAULT_RUN_FRAMES}", f"hydra.run.dir={run_dir}", "progress=false")
    return run_dir


@pytest.mark.parametrize("fixture, keys", [("nav_run", NAV_KEYS), ("panda_run", PANDA_KEYS)])
def test_training_leaves_the_run_folder(fixture, keys, request):
    run_dir = request.getfixturevalue(fixture)
    for name in RUN_FILES:
        assert (run_dir / name).is_file() and (run_dir / name).stat().st_size > 0, name
    result = json.loads((run_dir / "eval.json").read_text())
    assert result["frames"] == DEFAULT_RUN_FRAMES
    assert set(result["modes"]) == {"policy", "bcf", "prior"}
    for summary in result["modes"].values():
        assert keys <= set(summary)
    state = read_file(run_dir / "checkpoint.pt")
    assert state["frames"] == DEFAULT_RUN_FRAMES
    assert state["buffer"]["rows"].batch_size[0] == DEFAULT_RUN_FRAMES  # every collected transition is kept
    # Each task's own learning rate (optim_env/<env>.yaml) is the one the run trained with: in its
    # saved configuration and in the optimiser's state.
    lr = {"nav_run": 1e-3, "panda_run": 3e-4}[fixture]
    saved = yaml.safe_load((run_dir / "config.yaml").read_text())
    assert saved["optim"]["lr"] == lr and "optim_env" not in saved
    assert {group["lr"] for group in state["agent"]["optimiser"]["param_groups"]} == {lr}


def largest_action_disagreement(loc: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """[states] the largest joint's std over members of E[tanh(u_m)], u_m ~ N(loc, scale^2), by Gauss-Hermite
    quadrature (60 nodes) in float64: written here from the definition, apart from the package's moments."""
    nodes, weights = np.polynomial.hermite.hermgauss(60)
    means = (np.tanh(loc[..., None] + np.sqrt(2.0) * scale[..., None] * nodes) * weights).sum(-1) / np.sqrt(np.pi)
    return means.std(-2).max(-1)


def test_a_finished_panda_run_deploys_with_the_calibrated_floor_and_one_share(panda_run, nav_run, tmp_path):
    # deployment_env/panda.yaml: the blend, one pooled share and an ood_gate whose thresholds are the 0.9 / 0.99 quantiles
    # of the largest joint's action disagreement on BCF's rollouts of 20 training-distribution episodes, seed 1000.
    from bcf_trl.algorithms.agent import make_agent
    from bcf_trl.config.task_env import make_task_env
    from bcf_trl.trainers.evaluation import rollout_mode

    state = read_file(panda_run / "checkpoint.pt")
    resolved = state["deployment"]
    assert (resolved["fusion"], resolved["share_reduce"]) == ("blend", "pooled")
    assert resolved["calibration"]["quantiles"] == [0.9, 0.99]
    assert json.loads((panda_run / "eval.json").read_text())["deployment"] == resolved
    assert "deployment" not in read_file(nav_run / "checkpoint.pt")  # nav deploys as it trains
    cfg = state["config"]  # the trained fusion: the calibration rolls BCF out as it explored
    assert (cfg["fusion"], cfg["share_reduce"], cfg.get("ood_gate")) == ("product", "none", None)
    agent = make_agent(cfg, make_task_env(cfg, 1))
    agent.load_state_dict(state["agent"])
    rollout = rollout_mode(make_task_env(cfg, 20), agent.policy, "bcf", 1000)
    done = rollout["next", "done"].squeeze(-1).numpy()
    steps = done.shape[1]
    last = np.where(done.any(1), done.argmax(1), steps - 1)
    inside = np.arange(steps)[None, :] <= last[:, None]  # each world's first episode
    values = largest_action_disagreement(rollout["ensemble_loc"].double().numpy(), rollout["ensemble_scale"].double().numpy())[inside]
    np.testing.assert_allclose(resolved["ood_gate"], np.quantile(values, [0.9, 0.99]), rtol=1e-4)  # float32 rollouts
    # The deploy file fuses as the run deploys, and so does an evaluation of the checkpoint itself.
    out = tmp_path / "policy.pt"
    run(REPO / "recipes" / "export.py", f"checkpoint={panda_run / 'checkpoint.pt'}", f"out={out}")
    deployed = read_file(out)["config"]
    assert (deployed["fusion"], deployed["share_reduce"], deployed["ood_gate"]) == ("blend", "pooled", resolved["ood_gate"])
    # calibrate_gate.py --default-deployment, on the same weights written before there was a deployment,
    # resolves the same thresholds through the recipe's path.
    bare = tmp_path / "bare.pt"
    torch.save({k: v for k, v in state.items() if k != "deployment"}, bare)
    proc = run(REPO / "recipes" / "calibrate_gate.py", "--file", str(bare), "--default-deployment", "--out", str(tmp_path / "redeployed" / "policy.pt"))
    assert last_json(proc.stdout)["ood_gate"] == resolved["ood_gate"]


def test_a_run_asked_for_a_detector_deploys_with_it(tmp_path):
    # deployment.novelty_gate in the run's config: the finished run fits the detector and its checkpoint's BCF
    # and eval.json's summary carry the same gate (the trainer's finish sets it on the policy it evaluates).
    from bcf_trl.deploy import load

    run(TRAIN, "env=nav", *TINY, "collector.total_frames=200", "plot=false", "deployment.novelty_gate=[0.9,0.99]",
        "deployment.calibration_episodes=2", f"hydra.run.dir={tmp_path}")
    summary = json.loads((tmp_path / "eval.json").read_text())["deployment"]["novelty"]
    detector = load(tmp_path / "checkpoint.pt")._policy.novelty
    assert detector is not None and summary["reference_states"] == 2 * 500 == detector.reference.shape[0]
    np.testing.assert_allclose([detector.low, detector.high], summary["gate"], rtol=1e-6)
    # The checkpoint loads as its deploy file does (recipes/export.py), the same step for the same sensors.
    run(EXPORT, f"checkpoint={tmp_path / 'checkpoint.pt'}", f"out={tmp_path / 'policy.pt'}")
    from_checkpoint, from_file = load(tmp_path / "checkpoint.pt"), load(tmp_path / "policy.pt")
    rng = np.random.default_rng(0)
    for _ in range(3):
        sensors = {key: rng.uniform(0.1, 1.0, shape).astype(np.float32) for key, shape in from_file._shapes.items()}
        np.testing.assert_array_equal(from_checkpoint.act(sensors)[0], from_file.act(sensors)[0])


def test_a_calibrated_nav_deploy_file_carries_its_detector(nav_run, tmp_path):
    # The trainer's own calibration on a finished nav run's weights, asked for a detector; the deploy file holds
    # its reference set and the loader's BCF reads it, with the gate's quantiles recomputed here from a rollout.
    from bcf_trl.algorithms.agent import make_agent
    from bcf_trl.config.task_env import make_task_env
    from bcf_trl.config.validate import deployed_config, deployment_summary
    from bcf_trl.deploy import load
    from bcf_trl.deploy.deploy_file import agent_deploy_state, write_deploy_file
    from bcf_trl.trainers.calibration import calibrate_deployment
    from bcf_trl.trainers.evaluation import rollout_mode

    state = read_file(nav_run / "checkpoint.pt")
    block = {**state["config"]["deployment"], "novelty_gate": [0.5, 0.95], "calibration_episodes": 3, "calibration_seed": 1000}
    cfg = {**state["config"], "deployment": block}
    agent = make_agent(cfg, make_task_env(cfg, 1))
    agent.load_state_dict(state["agent"])
    resolved = calibrate_deployment(cfg, agent.policy)
    rollout = rollout_mode(make_task_env(cfg, 3), agent.policy, "bcf", 1000)
    done = rollout["next", "done"].squeeze(-1).numpy()
    steps = done.shape[1]
    last = np.where(done.any(1), done.argmax(1), steps - 1)
    inside = np.arange(steps)[None, :] <= last[:, None]
    x = rollout["observation"].double().numpy()[inside]
    episode = np.broadcast_to(np.arange(3)[:, None], inside.shape)[inside]
    z = (x - x.mean(0)) / np.maximum(x.std(0, ddof=1), 1e-3)
    loo = np.empty(len(x))
    for e in range(3):
        loo[episode == e] = np.sqrt(((z[episode == e][:, None] - z[episode != e][None]) ** 2).sum(-1)).min(1)
    np.testing.assert_allclose(resolved["novelty"]["gate"], np.quantile(loo, [0.5, 0.95]), rtol=1e-4)
    assert deployment_summary(resolved)["novelty"]["reference_states"] == len(x)
    deployed = deployed_config(cfg, resolved)
    out = write_deploy_file(agent_deploy_state(agent, deployed, int(state["frames"]), 0, nav_run), tmp_path / "policy.pt")
    detector = load(out)._policy.novelty
    assert detector is not None
    np.testing.assert_allclose([detector.low, detector.high], resolved["novelty"]["gate"])
    robot = load(out)
    sensors = {"observation": x[0].astype(np.float32), **{name: rollout["sensors", name][0, 0].numpy() for name in robot.required if name != "observation"}}
    action, _ = robot.act(sensors)
    assert np.isfinite(action).all() and np.abs(action).max() <= 1.0


@pytest.mark.parametrize("fixture, env_name, keys", [("nav_run", "nav", NAV_KEYS), ("panda_run", "panda", PANDA_KEYS)])
def test_evaluate_checkpoint_prints_all_three_modes(fixture, env_name, keys, request, tmp_path):
    run_dir = request.getfixturevalue(fixture)
    proc = run(EVALUATE, f"env={env_name}", f"checkpoint={run_dir / 'checkpoint.pt'}", "episodes=3", "seed=0", "plot=true", f"hydra.run.dir={tmp_path}")
    result = last_json(proc.stdout)
    figures = [Path(p) for p in result["figures"]]
    assert len(figures) == 3 and all(p.parent == tmp_path and p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in figures)
    assert result["env"] == env_name and set(result["modes"]) == {"prior", "policy", "bcf"}
    for summary in result["modes"].values():
        assert keys <= set(summary)
    assert json.loads((tmp_path / "eval.json").read_text())["modes"] == result["modes"]


def test_evaluate_on_an_arena_file_that_is_not_shipped(nav_run, tmp_path):
    from bcf_trl.envs.navigation import arena as arena_module

    shipped = sorted(Path(arena_module.__file__).parent.joinpath("arenas").glob("*.yaml"))[0]
    custom = tmp_path / "my_lab.yaml"
    shutil.copy(shipped, custom)
    proc = run(EVALUATE, "env=nav", f"checkpoint={nav_run / 'checkpoint.pt'}", "episodes=2", f"env.arena_file={custom}", f"hydra.run.dir={tmp_path / 'eval'}")
    assert set(last_json(proc.stdout)["modes"]) == {"prior", "policy", "bcf"}


def test_evaluate_video_writes_one_gif_per_mode_with_a_frame_per_step(nav_run, tmp_path):
    from PIL import Image

    from bcf_trl.algorithms.agent import make_agent
    from bcf_trl.config.task_env import make_task_env
    from bcf_trl.core.checkpoint import load_checkpoint
    from bcf_trl.trainers.evaluation import evaluate_modes

    horizon, dpi = 40, 40  # a short episode and small frames keep the test to seconds
    checkpoint = nav_run / "checkpoint.pt"
    overrides = (f"env.max_episode_steps={horizon}", "episodes=1", "seed=0")
    proc = run(EVALUATE, "env=nav", f"checkpoint={checkpoint}", *overrides, "video=true", f"video_dpi={dpi}", f"hydra.run.dir={tmp_path}")
    videos = [Path(p) for p in last_json(proc.stdout)["videos"]]
    assert [p.name for p in videos] == [f"video_nav_{mode}.gif" for mode in ("prior", "policy", "bcf")]
    # The episode lengths, from an evaluation of the same checkpoint and seed in this process.
    state = load_checkpoint(checkpoint, expect_env="nav")
    cfg = {**state["config"], "env": {**state["config"]["env"], "max_episode_steps": horizon}}
    env = make_task_env(cfg, 1)
    agent = make_agent(cfg, env)
    agent.load_state_dict(state["agent"])
    _, rollouts = evaluate_modes(env, agent.policy, ["prior", "policy", "bcf"], seed=0, keep_rollouts=True)
    for path, (mode, rollout) in zip(videos, rollouts.items()):
        done = rollout.get(("next", "done"))[0, :, 0]
        steps = int(torch.nonzero(done)[0]) + 1
        with Image.open(path) as gif:
            assert gif.format == "GIF" and gif.size == (8 * dpi, round(4.5 * dpi)), (mode, gif.size)
            assert gif.n_frames == steps, (mode, gif.n_frames, steps)
            gif.seek(gif.n_frames - 1)  # every frame decodes
            assert np.asarray(gif.convert("RGB")).std() > 0


def params_of(checkpoint: Path) -> dict[str, torch.Tensor]:
    state = read_file(checkpoint)
    return {k: v for k, v in state["agent"]["loss"].items() if torch.is_tensor(v)}


def test_resume_after_sigkill_matches_an_uninterrupted_run(tmp_path):
    common = [*TINY, "env=nav", "seed=3", "checkpoint_every=200"]
    total = "collector.total_frames=600"
    reference, interrupted = tmp_path / "reference", tmp_path / "interrupted"
    run(TRAIN, *common, total, f"hydra.run.dir={reference}")

    # Start the same run, SIGKILL it once its first checkpoint exists, then resume.
    proc = subprocess.Popen(
        [sys.executable, str(TRAIN), *common, total, f"hydra.run.dir={interrupted}"],
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    checkpoint = interrupted / "checkpoint.pt"
    deadline = time.time() + 300
    while not checkpoint.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    killed_at = read_file(checkpoint)
    assert 200 <= killed_at["frames"] < 600, "the run must be killed mid-way (after a checkpoint, before the end)"
    assert killed_at["buffer"]["rows"].batch_size[0] == killed_at["frames"]

    proc = run(TRAIN, *common, total, "resume=true", f"hydra.run.dir={interrupted}")
    resumed = read_file(checkpoint)
    assert resumed["frames"] == 600
    # The resumed buffer starts with exactly the checkpointed rows.
    assert torch.equal(resumed["buffer"]["rows"]["observation"][: killed_at["frames"]], killed_at["buffer"]["rows"]["observation"])
    ref, res = params_of(reference / "checkpoint.pt"), params_of(checkpoint)
    assert ref.keys() == res.keys()
    for key in ref:
        assert torch.equal(ref[key], res[key]), key


def test_multiple_collector_workers(tmp_path):
    proc = run(TRAIN, *TINY, "env=nav", "env.max_episode_steps=50", "collector.workers=2", "collector.total_frames=300", f"hydra.run.dir={tmp_path}")
    assert last_json(proc.stdout)["frames"] == 300
    assert read_file(tmp_path / "checkpoint.pt")["buffer"]["rows"].batch_size[0] == 300


def test_sigterm_writes_a_checkpoint_and_stops(tmp_path):
    proc = subprocess.Popen(
        [sys.executable, str(TRAIN), *TINY, "env=nav", "collector.total_frames=100000", "checkpoint_every=100000", f"hydra.run.dir={tmp_path}"],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    metrics = tmp_path / "metrics.csv"
    deadline = time.time() + 300
    while (not metrics.exists() or len(metrics.read_text().splitlines()) < 4) and time.time() < deadline:
        time.sleep(0.1)
    proc.send_signal(signal.SIGTERM)
    stdout, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0
    result = json.loads(stdout.strip().splitlines()[-1])
    assert result["interrupted"] is True
    state = read_file(tmp_path / "checkpoint.pt")
    assert 0 < state["frames"] < 100000 and state["frames"] == result["frames"]


@pytest.mark.parametrize(
    "overrides, field",
    [
        (["algo=nope"], "algo"),
        (["sigma_d=-1"], "sigma_d"),
        (["members=0"], "members"),
        (["prior=rrmc"], "prior"),
    ],
)
def test_bad_training_overrides_exit_with_one_line(overrides, field, tmp_path):
    proc = run(TRAIN, *overrides, f"hydra.run.dir={tmp_path}", check=False, timeout=120)
    assert proc.returncode != 0
    lines = [line for line in proc.stderr.strip().splitlines() if line.strip()]
    assert "Traceback" not in proc.stderr
    assert field in lines[-1], proc.stderr


def test_bad_evaluation_inputs_exit_with_one_line(nav_run, tmp_path):
    for overrides, field in (
        (["env=panda", f"checkpoint={nav_run / 'checkpoint.pt'}"], "env"),
        (["env=nav", f"checkpoint={tmp_path / 'missing.pt'}"], "checkpoint"),
    ):
        proc = run(EVALUATE, *overrides, "episodes=1", f"hydra.run.dir={tmp_path}", check=False, timeout=120)
        assert proc.returncode != 0
        assert "Traceback" not in proc.stderr
        assert field in proc.stderr.strip().splitlines()[-1], proc.stderr
