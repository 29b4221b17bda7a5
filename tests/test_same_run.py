"""recipes/same_run.py: one command run twice on one machine is the same run; another seed is not.

The repeat is the reproducibility the committed results rest on (a run's numbers are exact on the host that
made it); the comparison's verdicts are checked against direct reads of the files.
"""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from bcf_trl.core.checkpoint import read_file
from bcf_trl.reports.same_run import compare_runs

REPO = Path(__file__).resolve().parents[1]
TRAIN = REPO / "recipes" / "bcf_sac.py"
SAME_RUN = REPO / "recipes" / "same_run.py"
TINY = [
    "env=nav", "members=2", "network.actor_hidden=[32,32]", "network.critic_hidden=[32,32]", "mc_samples=8",
    "optim.batch_size=32", "optim.warmup_frames=100", "collector.frames_per_batch=50", "collector.total_frames=300",
    "eval.episodes=1", "eval.every_frames=150", "logger.every_frames=50", "checkpoint_every=150", "threads=1",
    "plot=false", "progress=false",
]


def train(run_dir: Path, seed: int) -> Path:
    subprocess.run([sys.executable, str(TRAIN), *TINY, f"seed={seed}", f"hydra.run.dir={run_dir}"], cwd=REPO, check=True,
                   capture_output=True, timeout=600)
    return run_dir


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("same_run")
    return {"a": train(root / "a", 0), "repeat": train(root / "repeat", 0), "other_seed": train(root / "other_seed", 1)}


def rows(folder: Path) -> list[dict[str, str]]:
    with open(folder / "metrics.csv", newline="") as handle:
        return list(csv.DictReader(handle))


def test_a_repeat_on_one_machine_is_the_same_run(runs):
    a, repeat = runs["a"], runs["repeat"]
    assert json.loads((a / "eval.json").read_text())["modes"] == json.loads((repeat / "eval.json").read_text())["modes"]
    report = compare_runs(a, repeat)
    assert report["same"], report
    assert report["checkpoint"]["tensors"][0] > 20 and report["metrics"]["rows"][0] == len(rows(a))


def test_another_seed_is_another_run(runs):
    a, other = runs["a"], runs["other_seed"]
    weights_a, weights_b = read_file(a / "checkpoint.pt"), read_file(other / "checkpoint.pt")
    assert weights_a.keys() == weights_b.keys()
    report = compare_runs(a, other)
    assert not report["same"]
    assert report["checkpoint"]["differ"] and report["metrics"]["differ"]


def test_wall_clock_columns_do_not_count_and_a_changed_metric_is_named(runs, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(runs["a"], copy)
    table = rows(copy)
    table[-1]["time/elapsed_s"] = "1e9"
    loss_row = next(i for i, row in enumerate(table) if row["loss/loss_qvalue"])
    table[loss_row]["loss/loss_qvalue"] = "123.0"
    with open(copy / "metrics.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(table[0]))
        writer.writeheader()
        writer.writerows(table)
    report = compare_runs(runs["a"], copy)
    assert report["metrics"]["differ"] == [f"frames {table[loss_row]['frames']}: loss/loss_qvalue"]
    assert report["checkpoint"]["differ"] == [] and not report["same"]


def test_the_recipe_exits_by_verdict_and_names_a_missing_file(runs, tmp_path):
    def same_run(a: Path, b: Path) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, str(SAME_RUN), str(a), str(b)], cwd=REPO, capture_output=True, text=True)

    assert same_run(runs["a"], runs["repeat"]).returncode == 0
    differs = same_run(runs["a"], runs["other_seed"])
    assert differs.returncode == 1 and json.loads(differs.stdout)["same"] is False
    (tmp_path / "eval.json").write_text("{}")
    missing = same_run(runs["a"], tmp_path)
    assert missing.returncode == 2
    assert missing.stderr.strip() == f"error: {tmp_path}: not a finished run folder, it has no metrics.csv, checkpoint.pt"
