"""Bad configuration, tried row by row: each override gives one line that names the field.

This module is the table: ``BAD_TRAINING`` and ``BAD_EVALUATION`` list the
overrides and the field the message must name. Each row is composed with the
recipes' hydra configuration in-process (``bcf_trl.config.compose``) and
handed to what the recipe runs (``Trainer`` / ``run_evaluation``), so a value
that only the env or the controller can judge is judged where it is used.
Two rows also go through the real command line (exit status 2, one line on
stderr).

    python tests/test_bad_config.py      # prints the Markdown table of docs/RESULTS.md
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from bcf_trl.config.compose import compose_config
from bcf_trl.core.exceptions import BCFError, ConfigError

REPO = Path(__file__).resolve().parents[1]
CONFIG_DIR = REPO / "recipes" / "config"

MALFORMED_ARENA = "name: broken\nsize: [12.0, 6.0\nobstacles: []\n"
ARENA_WITH_TRIANGLE = """name: triangle
size: [12.0, 6.0]
obstacles:
  - {type: triangle, center: [0.0, 0.0]}
start_region: [[-5.5, -2.5], [-3.5, 2.5]]
goal_region: [[3.5, -2.5], [5.0, 2.5]]
"""
ARENA_OVERLAPPING = """name: overlap
size: [12.0, 6.0]
obstacles: []
start_region: [[-5.5, -2.5], [1.0, 2.5]]
goal_region: [[0.0, -2.5], [5.0, 2.5]]
"""

# (overrides, field the one-line message must name, what is wrong, the message's pattern of what is wrong). The
# field is the message's subject (at its start, or after the arena file's name); the pattern, searched in the rest,
# says what is wrong and repeats the bad value. {dir} is a folder with the arena files above.
BAD_TRAINING = [
    (["members=0"], "members", "range", r"must be an integer >= 1, got 0$"),
    (["members=abc"], "members", "type", r"must be an integer >= 1, got 'abc'$"),
    (["members=2.5"], "members", "type", r"must be an integer >= 1, got 2\.5$"),
    (["sigma_d=-1"], "sigma_d", "range", r"must be > 0, got -1$"),
    (["sigma_d=[0.5,0.5,0.5]"], "sigma_d", "one value per action: nav has 2", r"a scalar or 2 values, got shape \(3,\)$"),
    (["sigma_model=-0.1"], "sigma_model", "range", r"must be >= 0, got -0\.1$"),
    (["mc_samples=0"], "mc_samples", "range", r"must be an integer >= 1, got 0$"),
    (["prior_space=tanh"], "prior_space", "unknown choice", r"unknown value 'tanh'; choose one of \[.*'atanh_mean'"),
    (["fusion=sum"], "fusion", "unknown choice", r"unknown value 'sum'; choose one of \['product', 'blend'\]$"),
    (["policy_spread=own"], "policy_spread", "unknown choice", r"unknown value 'own'; choose one of \[.*'action_mixture'\]$"),
    (["share_reduce=min"], "share_reduce", "unknown choice", r"unknown value 'min'; choose one of \['none', 'max', 'mean', 'pooled', 'task'\]$"),
    (["policy_spread=action_disagreement", "share_gate=[0.3,0.1]"], "share_gate", "range", r"expected finite 0 <= low < high, got \[0\.3, 0\.1\]$"),
    (["share_gate=[0.1,0.3]"], "share_gate", "gate on a pre-squash spread", r"gates a spread in action units; policy_spread must be one of \[.*\], got 'mixture'$"),
    (["optim.gamma=1.5"], "optim.gamma", "range", r"must lie in \(0\.0, 1\.0\], got 1\.5$"),
    (["optim.lr=0"], "optim.lr", "range", r"must lie in \(0\.0, inf\], got 0$"),
    (["optim.lr=nan"], "optim.lr", "not a finite number", r"must be finite, got nan$"),
    (["optim.target_entropy=inf"], "optim.target_entropy", "not a finite number", r"must be finite, got inf$"),
    (["optim.polyak=1.0"], "optim.polyak", "range", r"must lie in \[0\.0, 1\.0\), got 1\.0$"),
    (["optim.loop_critics=maybe"], "optim.loop_critics", "not a bool", r"expected true or false, got 'maybe'$"),
    (["optim.loss_function=huber"], "optim.loss_function", "unknown choice", r"unknown value 'huber'; choose one of \[.*'smooth_l1'"),
    (["optim.bc_schedule=[[5000,0.1],[4000,0.0]]"], "optim.bc_schedule", "frames not increasing", r"frames must increase .*got 4000 after 5000$"),
    (["optim.bc_schedule=[[5000,-0.1]]"], "optim.bc_schedule", "range", r"weight at 5000 frames: must lie in \[0\.0, inf\], got -0\.1$"),
    (["optim.bc_schedule=[5000,0.1]"], "optim.bc_schedule", "not a list of pairs", r"must be a \[frames, weight\] pair, got 5000$"),
    (["optim.bc_schedule=[[10000,0.1]]"], "optim.bc_schedule", "a step past collector.total_frames", r"step at 10000 frames is not before collector\.total_frames \(9000\)"),
    (["algo=kl", "optim.bc_schedule=[[500,0.1]]"], "optim.bc_schedule", "kl has no behaviour term", r"algo=kl's actor loss has the KL term instead"),
    (["buffer.size=10"], "buffer.size", "inconsistent with optim.batch_size", r"must be >= optim\.batch_size \(100\), got 10$"),
    (["collector.env_batch=4", "collector.frames_per_batch=150"], "collector.frames_per_batch", "not a multiple of env_batch", r"multiple of collector\.env_batch \(4\), got 150$"),
    (["checkpoint_every=250"], "checkpoint_every", "not a multiple of frames_per_batch", r"multiple of collector\.frames_per_batch \(100\), got 250$"),
    (["eval.modes=[bcf,fused]"], "eval.modes", "unknown deploy mode", r"unknown mode 'fused' of algo=bcf"),
    (["logger.backend=mlflow"], "logger.backend", "unknown choice", r"unknown value 'mlflow'; choose one of \[.*'tensorboard'"),
    (["network.actor_hidden=[]"], "network.actor_hidden", "empty", r"non-empty list of positive integers, got \[\]$"),
    (["network.critic_layer_norm=maybe"], "network.critic_layer_norm", "not a bool", r"true or false, got 'maybe'$"),
    (["seed=-1"], "seed", "range", r"must be an integer >= 0, got -1$"),
    (["threads=0"], "threads", "range", r"must be auto or an integer >= 1, got 0$"),
    (["device=gpu"], "device", "unknown device", r"expected auto, cpu, cuda or cuda:N, got 'gpu'$"),
    (["buffer.device=disk"], "buffer.device", "unknown device", r"expected null, cpu, cuda or cuda:N, got 'disk'$"),
    (["skip_finished=maybe"], "skip_finished", "not a bool", r"expected true or false, got 'maybe'$"),
    (["env=mars"], "env", "unknown group choice", r"unknown value 'mars'; choose one of \['nav', 'panda'\]$"),
    (["algo=nope"], "algo", "unknown group choice", r"unknown value 'nope'; choose one of \[.*'bcf'.*'sac'\]$"),
    (["prior=rrmc"], "prior.name", "a Panda prior for env=nav", r"'rrmc' is a prior for env=panda, not env=nav$"),
    (["env=panda", "prior=apf"], "prior.name", "a navigation prior for env=panda", r"'apf' is a prior for env=nav, not env=panda$"),
    (["optim.lrr=0.1"], "optim.lrr", "misspelled nested key", r"unknown key; the keys under optim are \[.*'lr'"),
    (["+optim.lrr=0.1"], "optim.lrr", "misspelled nested key, added with +", r"unknown key; the keys under optim are \[.*'lr'"),
    (["+prior.options.heading_gian=2"], "prior.options.heading_gian", "misspelled controller option", r"unknown key; the keys under prior\.options are \[.*'heading_gain'"),
    (["+env.laser_beam=30"], "env.laser_beam", "misspelled env option", r"unknown key; the keys under env are \[.*'laser_beams'"),
    (["+momentum=0.9"], "momentum", "unknown top-level key", r"unknown key; the keys at the top level are \["),
    (["optim=3"], "optim", "a section replaced by a value", r"expected a section with keys \[.*\], got 3$"),
    (["prior.options.heading_gain=-1"], "prior.options.heading_gain", "controller gain out of range", r"must be > 0, got -1$"),
    (["env.max_episode_steps=0"], "env.max_episode_steps", "env option out of range", r"positive integer, got 0$"),
    (["env=panda", "env.goal_region.x=[0.6,0.3]"], "env.goal_region.x", "empty interval", r"lo 0\.6 > hi 0\.3$"),
    (["env.arena_file={dir}/missing.yaml"], "env.arena_file", "missing arena file", r"cannot read '.*missing\.yaml': .*No such file"),
    (["env.arena_file={dir}/malformed.yaml"], "env.arena_file", "malformed arena YAML", r"'.*malformed\.yaml' is not valid YAML at line 3"),
    (["env.arena_file={dir}/triangle.yaml"], "obstacles[0].type", "unknown obstacle type", r"expected 'box' or 'cylinder', got 'triangle'$"),
    (["env.arena_file={dir}/overlap.yaml"], "start_region", "start region overlaps the goal region", r"overlaps goal_region"),
    (["env.switch_arena_at_frames=3000"], "env.switch_arena_file", "arena switch without the arenas", r"needed with switch_arena_at_frames=3000"),
    (["env.switch_arena_file=office"], "env.switch_arena_at_frames", "arena switch without the frame", r"needed with switch_arena_file='office'"),
    (["env.switch_arena_at_frames=0", "env.switch_arena_file=office"], "env.switch_arena_at_frames", "range", r"positive integer, got 0$"),
    (["env.switch_arena_at_frames=3000", "env.switch_arena_file=mars"], "env.switch_arena_file", "unknown arena", r"'mars' is neither a file nor a shipped arena"),
    (["env.switch_arena_at_frames=3000", "env.switch_arena_file=office", "collector.workers=2"], "env.switch_arena_at_frames", "arena switch with worker processes", r"needs collector\.workers=1"),
    (["env=panda", "+env.switch_arena_at_frames=3000"], "env.switch_arena_at_frames", "arena switch on env=panda", r"unknown key; the keys under env are \[.*'velocity_cap'\]$"),
    (["resume=true"], "checkpoint", "resume without a checkpoint", r"no such file '.*checkpoint\.pt'$"),
]
BAD_EVALUATION = [
    (["episodes=0"], "episodes", "range", r"must be an integer >= 1, got 0$"),
    (["modes=[bcf,fused]"], "modes", "unknown deploy mode", r"unknown mode 'fused'; choose from \["),
    (["algo=bcf"], "checkpoint", "no checkpoint to evaluate", r"required unless algo=prior"),
    (["checkpoint={dir}/missing.pt"], "checkpoint", "missing checkpoint file", r"no such file '.*missing\.pt'$"),
    (["+episode=5"], "episode", "misspelled key", r"unknown key; the keys at the top level are \[.*'episodes'"),
    (["deploy_share_gate=[0.1]"], "deploy_share_gate", "not a pair", r"expected \[low, high\] \(action units\), got \[0\.1\]$"),
    (["deploy_sigma_d=-0.1"], "deploy_sigma_d", "range", r"must be > 0, got -0\.1$"),
]


def arena_dir() -> Path:
    folder = Path(tempfile.mkdtemp(prefix="bad_config_"))
    (folder / "malformed.yaml").write_text(MALFORMED_ARENA)
    (folder / "triangle.yaml").write_text(ARENA_WITH_TRIANGLE)
    (folder / "overlap.yaml").write_text(ARENA_OVERLAPPING)
    return folder


def error_of(config_name: str, overrides: list[str], folder: Path) -> BCFError:
    """The error the recipe ``config_name`` raises for ``overrides`` (AssertionError if it accepts them)."""
    from bcf_trl.reports.evaluate_cli import run_evaluation
    from bcf_trl.trainers.training import Trainer

    overrides = [o.replace("{dir}", str(folder)) for o in overrides]
    run_dir = folder / ("run_" + "_".join(overrides).replace("/", "_")[:80])
    try:
        cfg = compose_config(CONFIG_DIR, config_name, [*overrides, "progress=false"])
        if config_name == "config":
            Trainer(cfg, run_dir)
        else:
            run_evaluation(cfg, run_dir)
    except BCFError as err:
        return err
    raise AssertionError(f"{overrides} was accepted")


@pytest.fixture(scope="module")
def folder() -> Path:
    return arena_dir()


def _check(err: BCFError, field: str, wrong: str) -> None:
    message = str(err)
    assert "\n" not in message, message
    # The field opens the message (a field name inside another sentence would not count) ...
    subject = re.match(r"^(arena '[^']*': )?" + re.escape(field) + r"(?=[: ])", message)
    assert subject, f"the message does not open with {field!r}: {message}"
    # ... and the rest says what is wrong.
    assert re.search(wrong, message[subject.end():]), f"{wrong!r} not in: {message}"
    assert isinstance(err, ConfigError) or field == "checkpoint", type(err)


@pytest.mark.parametrize("overrides, field, what, wrong", BAD_TRAINING, ids=[" ".join(r[0]) for r in BAD_TRAINING])
def test_bad_training_override_is_one_line_naming_the_field_and_the_fault(overrides, field, what, wrong, folder):
    _check(error_of("config", overrides, folder), field, wrong)


@pytest.mark.parametrize("overrides, field, what, wrong", BAD_EVALUATION, ids=[" ".join(r[0]) for r in BAD_EVALUATION])
def test_bad_evaluation_override_is_one_line_naming_the_field_and_the_fault(overrides, field, what, wrong, folder):
    _check(error_of("evaluate", overrides, folder), field, wrong)


@pytest.mark.parametrize(
    "script, overrides, field",
    [
        ("bcf_sac.py", ["+optim.lrr=0.1"], "optim.lrr"),
        ("bcf_sac.py", ["prior.options.gian=2"], "prior.options.gian"),
        ("evaluate.py", ["episodes=0"], "episodes"),
    ],
)
def test_the_command_line_exits_2_with_one_line(script, overrides, field, tmp_path):
    proc = subprocess.run(
        [sys.executable, str(REPO / "recipes" / script), *overrides, f"hydra.run.dir={tmp_path}"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=REPO,
        env={**os.environ, "HYDRA_FULL_ERROR": "0", "OMP_NUM_THREADS": "1"},
    )
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and lines[0].startswith("error: ") and field in lines[0], proc.stderr


def markdown_table() -> str:
    """The table of docs/RESULTS.md: each row's overrides and the message it gives."""
    folder = arena_dir()
    rows = ["| recipe | overrides | what is wrong | error |", "|---|---|---|---|"]
    for recipe, table in (("bcf_sac.py", BAD_TRAINING), ("evaluate.py", BAD_EVALUATION)):
        for overrides, _, what, _ in table:
            err = error_of("config" if recipe == "bcf_sac.py" else "evaluate", overrides, folder)
            message = str(err).replace(str(folder), "DIR").replace("|", "\\|")
            shown = " ".join(overrides).replace("{dir}", "DIR").replace("|", "\\|")
            rows.append(f"| {recipe} | `{shown}` | {what} | `{type(err).__name__}: {message}` |")
    return "\n".join(rows)


if __name__ == "__main__":
    print(markdown_table())
