"""recipes/same_cells.py: a deployment table evaluated again against its committed cells.

The verdicts are checked against cells written by hand, with the relative difference computed here from the two
values, and on a committed table against a copy of itself.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from bcf_trl.core.exceptions import ConfigError
from bcf_trl.reports.same_cells import compare_cells

REPO = Path(__file__).resolve().parents[1]
SAME_CELLS = REPO / "recipes" / "same_cells.py"
COMMITTED = REPO / "results" / "panda" / "budget_80k" / "deployment_3seeds"


def write_cell(root: Path, cell: str, modes: dict) -> None:
    path = root / cell / "eval.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"env": "nav", "episodes": 50, "modes": modes}))


BCF = {"success_rate": 0.96, "spl": 0.80312, "collision_rate": 0.0, "episodes": 50}
POLICY = {"success_rate": 0.98, "spl": 0.81654, "collision_rate": 0.02, "episodes": 50}


@pytest.fixture
def committed(tmp_path) -> Path:
    root = tmp_path / "committed"
    write_cell(root, "bcf/seed0/train", {"bcf": BCF, "policy": POLICY})
    write_cell(root, "bcf/seed0/unseen", {"bcf": BCF, "policy": POLICY})
    return root


def test_a_committed_table_against_a_copy_of_itself_is_the_same(tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(COMMITTED, copy)
    report = compare_cells(COMMITTED, copy)
    assert report["same"] and report["cells"] == len(list(COMMITTED.rglob("eval.json"))) == report["bit_identical"]
    assert report["largest_relative_difference"] == 0.0 and report["differ"] == {} and report["missing"] == []


def test_a_last_digit_is_a_difference_with_its_relative_size(committed, tmp_path):
    fresh = tmp_path / "fresh"
    shutil.copytree(committed, fresh)
    moved = 0.80312 * (1 + 3e-7)
    write_cell(fresh, "bcf/seed0/unseen", {"bcf": {**BCF, "spl": moved}, "policy": POLICY})
    report = compare_cells(committed, fresh)
    assert not report["same"] and report["bit_identical"] == 1 and report["cells"] == 2
    assert report["differ"] == {"bcf/spl": 1}
    assert report["largest_relative_difference"] == pytest.approx(abs(moved - 0.80312) / 0.80312, rel=1e-9)


def test_a_field_or_mode_only_one_side_reports_is_listed_not_counted(committed, tmp_path):
    fresh = tmp_path / "fresh"
    # the fresh cells evaluate BCF alone ('modes=[bcf]'), report a diagnostic the committed ones predate, and measure
    # a rate the committed ones wrote as null (not measured then)
    write_cell(committed, "bcf/seed0/train", {"bcf": {**BCF, "prior_invalid_rate": None}, "policy": POLICY})
    for cell in ("bcf/seed0/train", "bcf/seed0/unseen"):
        write_cell(fresh, cell, {"bcf": {**BCF, "policy_std_mean": 0.42, "prior_invalid_rate": 0.0}})
    report = compare_cells(committed, fresh)
    assert report["same"] and report["bit_identical"] == 2
    assert report["one_sided"] == ["bcf/policy_std_mean", "bcf/prior_invalid_rate", "policy (one side evaluates it)"]


def test_a_missing_cell_and_a_changed_count_are_not_the_same(committed, tmp_path):
    fresh = tmp_path / "fresh"
    write_cell(fresh, "bcf/seed0/train", {"bcf": {**BCF, "success_rate": 0.94}, "policy": POLICY})
    report = compare_cells(committed, fresh)
    assert not report["same"] and report["missing"] == [str(Path("bcf/seed0/unseen/eval.json"))]
    assert report["differ"] == {"bcf/success_rate": 1} and report["bit_identical"] == 0
    assert report["largest_relative_difference"] == pytest.approx(0.02 / 0.96, rel=1e-9)


def test_a_changed_word_has_no_relative_size(committed, tmp_path):
    fresh = tmp_path / "fresh"
    shutil.copytree(committed, fresh)
    write_cell(fresh, "bcf/seed0/train", {"bcf": {**BCF, "episodes": "fifty"}, "policy": POLICY})
    report = compare_cells(committed, fresh)
    assert report["differ"] == {"bcf/episodes": 1} and report["largest_relative_difference"] == float("inf")


def test_bad_folders_are_named(tmp_path, committed):
    with pytest.raises(ConfigError, match="holds no eval.json to compare"):
        compare_cells(tmp_path / "nothing", committed)
    with pytest.raises(ConfigError, match="not a folder"):
        compare_cells(committed, tmp_path / "nothing")


def test_the_recipe_exits_by_verdict(committed, tmp_path):
    def same_cells(a: Path, b: Path) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, str(SAME_CELLS), str(a), str(b)], cwd=REPO, capture_output=True, text=True)

    copy = tmp_path / "copy"
    shutil.copytree(committed, copy)
    assert same_cells(committed, copy).returncode == 0
    write_cell(copy, "bcf/seed0/train", {"bcf": {**BCF, "spl": 0.5}, "policy": POLICY})
    differs = same_cells(committed, copy)
    assert differs.returncode == 1 and json.loads(differs.stdout)["differ"] == {"bcf/spl": 1}
    bad = same_cells(tmp_path / "nothing", copy)
    assert bad.returncode == 2 and bad.stderr.strip() == f"error: {tmp_path / 'nothing'}: holds no eval.json to compare"
