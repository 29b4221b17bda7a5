"""recipes/plot_panda_goals.py on a tiny BCF reacher: the figure, and its numbers against recipes/evaluate.py."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest
import yaml

from bcf_trl.trainers.training import Trainer
from conftest import compose_config
from test_recipes import REPO, last_json

SCRIPT = REPO / "recipes" / "plot_panda_goals.py"
TINY = ["env=panda", "members=2", "mc_samples=4", "network.actor_hidden=[16,16]", "network.critic_hidden=[16,16]",
        "collector.total_frames=200", "optim.warmup_frames=100", "eval.every_frames=200", "eval.episodes=1",
        "eval.critic_diagnostics=false", "checkpoint_every=200", "progress=false", "plot=false"]


@pytest.fixture(scope="module")
def panda_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("panda_bcf")
    cfg = compose_config(*TINY)
    Trainer(cfg, run_dir).train()
    (run_dir / "config.yaml").write_text(yaml.safe_dump(cfg))
    return run_dir


def test_each_goals_numbers_are_those_of_an_ordinary_evaluation_of_that_episode(panda_run, tmp_path) -> None:
    out = tmp_path / "goals.png"
    checkpoint = panda_run / "checkpoint.pt"
    proc = subprocess.run([sys.executable, str(SCRIPT), "--checkpoint", str(checkpoint), "--sets", "train", "behind", "--seed", "3", "--out", str(out)],
                          capture_output=True, text=True, cwd=REPO, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = last_json(proc.stdout)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and json.loads(out.with_suffix(".json").read_text()) == summary
    for condition, region in (("train", []), ("behind", ["env.goal_region.x=[-0.6,-0.3]"])):
        goal = summary["goals"][condition]
        # The goal lies in its region: x in the training box, or behind the robot.
        assert (0.3 <= goal["goal"][0] <= 0.6) if condition == "train" else (-0.6 <= goal["goal"][0] <= -0.3)
        run_dir = tmp_path / f"eval_{condition}"
        evaluation = subprocess.run(
            [sys.executable, str(REPO / "recipes" / "evaluate.py"), "env=panda", f"checkpoint={checkpoint}", "episodes=1", "seed=3",
             "modes=[prior,policy,bcf]", f"hydra.run.dir={run_dir}", *region],
            capture_output=True, text=True, cwd=REPO, timeout=600,
        )
        assert evaluation.returncode == 0, evaluation.stderr[-3000:]
        modes = json.loads((run_dir / "eval.json").read_text())["modes"]
        for mode in ("prior", "policy", "bcf"):
            assert math.isclose(goal[mode]["manipulability_mean"], modes[mode]["manipulability_mean"], rel_tol=1e-5)
            assert (goal[mode]["reached_at_end"] and not goal[mode]["failed"]) == bool(modes[mode]["success_rate"])
        assert math.isclose(goal["bcf"]["prior_share_mean"], modes["bcf"]["prior_share_mean"], rel_tol=1e-4)
        # 1 is a share too: behind the robot the deployment's floor may hand the prior the whole arm.
        assert 0.0 < goal["bcf"]["prior_share_mean"] <= 1.0 and goal["bcf"]["policy_std_mean"] > 0.0
        # The mixture's variance is the members' own variance plus their disagreement (law of total variance):
        # per joint and step, so on average the mixture's std is at least each part's.
        bcf = goal["bcf"]
        assert bcf["members_own_std_mean"] > 0.0 and bcf["members_disagreement_mean"] > 0.0
        assert bcf["policy_std_mean"] >= max(bcf["members_own_std_mean"], bcf["members_disagreement_mean"]) - 1e-6


def test_a_missing_checkpoint_is_one_line(tmp_path) -> None:
    proc = subprocess.run([sys.executable, str(SCRIPT), "--checkpoint", str(tmp_path / "none.pt"), "--out", str(tmp_path / "x.png")],
                          capture_output=True, text=True, cwd=REPO, timeout=120)
    assert proc.returncode == 2 and proc.stderr.strip().endswith(f"--checkpoint: no file {str(tmp_path / 'none.pt')!r}")


def test_the_reach_trace_of_the_prior_mode_is_the_prior_and_matches_an_evaluation(panda_run, tmp_path) -> None:
    """recipes/trace_reach.py --mode prior: the mode's command is the prior's (cosine 1, same |command|),
    RRMC reaches every goal and holds it, and the closest distance is below the env's goal threshold."""
    checkpoint = panda_run / "checkpoint.pt"
    proc = subprocess.run([sys.executable, str(REPO / "recipes" / "trace_reach.py"), "--checkpoint", str(checkpoint), "--mode", "prior",
                           "--episodes", "2", "--seed", "5"], capture_output=True, text=True, cwd=REPO, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = last_json(proc.stdout)
    for episode in result["per_episode"]:
        assert math.isclose(episode["cosine_to_prior_before_reach"], 1.0, rel_tol=1e-6)
        assert math.isclose(episode["command_abs_before_reach"], episode["prior_abs_before_reach"], rel_tol=1e-9)
        assert episode["end"] == "time limit" and episode["steps"] == 200 and episode["reached_at_end"]
        assert episode["first_reach_step"] is not None and episode["min_distance_m"] < 0.05
    assert result["summary"]["reached_at_end_rate"] == 1.0 and result["summary"]["ends"] == {"time limit": 2, "joint limit": 0, "collision": 0}
