"""Every deploy file committed under results/ still loads with this bcf_trl.

The package was reorganised into subpackages (``bcf_trl.fusion`` became
``bcf_trl.modules.fusion``, and so on). A file whose pickle named a class by its
old module path would no longer load; these tests read the globals every
committed ``.pt`` names and load one file of each (env, algorithm) through
:func:`bcf_trl.deploy.load`, so that a move that strands a file fails here.
Today the files name only torch and ``collections`` globals (their weights are
plain tensors, their configuration plain dicts), so no import alias for old
paths is needed.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import pickletools
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

from bcf_trl.config.task_env import make_task_env
from bcf_trl.core.checkpoint import DEPLOY_VERSION, is_deploy_file, load_checkpoint
from bcf_trl.core.shipped import resolve_deploy_file
from bcf_trl.deploy import frame_sensors, load

REPO = Path(__file__).resolve().parents[1]


def committed_pt_files() -> list[Path]:
    try:
        listed = subprocess.run(["git", "ls-files", "*.pt"], cwd=REPO, capture_output=True, text=True, check=True).stdout.split()
    except (OSError, subprocess.CalledProcessError):  # not a git checkout (a source archive): every .pt under results/
        return sorted((REPO / "results").rglob("*.pt"))
    return sorted(REPO / name for name in listed)


FILES = committed_pt_files()
# One deploy file per (env, algorithm) as shipped, plus a snapshot (written by the trainer mid-run).
SHIPPED = sorted(p for p in FILES if p.name == "policy.pt" and p.parent.parent.parent == REPO / "results")
SNAPSHOTS = [p for p in FILES if p.parent.name == "snapshots"][:1]


def pickled_globals(path: Path) -> set[str]:
    """``module.qualname`` of every global the file's pickle names (the classes and functions it needs to import)."""
    with zipfile.ZipFile(path) as archive:
        data = archive.read(next(n for n in archive.namelist() if n.endswith("/data.pkl")))
    found, strings = set(), []
    for opcode, arg, _ in pickletools.genops(data):
        if opcode.name in ("SHORT_BINUNICODE", "BINUNICODE", "UNICODE", "BINUNICODE8"):
            strings.append(arg)
        elif opcode.name == "GLOBAL":
            found.add(arg.replace(" ", "."))
        elif opcode.name == "STACK_GLOBAL":
            found.add(f"{strings[-2]}.{strings[-1]}")
    return found


def resolves(dotted: str) -> bool:
    parts = dotted.split(".")
    for cut in range(len(parts) - 1, 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        try:
            for attr in parts[cut:]:
                obj = getattr(obj, attr)
        except AttributeError:
            return False
        return True
    return False


def test_the_committed_deploy_files_are_found():
    assert len(FILES) >= 24 and len(SHIPPED) >= 14 and SNAPSHOTS, (len(FILES), len(SHIPPED))


def test_every_global_a_committed_file_names_still_imports():
    names: dict[str, list[str]] = {}
    for path in FILES:
        for name in pickled_globals(path):
            names.setdefault(name, []).append(str(path.relative_to(REPO)))
    stranded = {name: files[:3] for name, files in names.items() if not resolves(name)}
    assert not stranded, f"pickled globals that no longer import (add an alias for the old path): {stranded}"
    # None names a bcf_trl class: a move of the package cannot strand them.
    assert not [name for name in names if name.startswith("bcf_trl")], sorted(names)


def test_every_committed_file_reads_as_a_deploy_file_of_this_version():
    for path in FILES:
        state = load_checkpoint(path)
        assert is_deploy_file(state) and state["format_version"] == DEPLOY_VERSION, path


@pytest.mark.parametrize("path", SHIPPED + SNAPSHOTS, ids=lambda p: str(p.relative_to(REPO / "results")))
def test_a_committed_deploy_file_loads_and_acts(path):
    robot = load(path)
    state = load_checkpoint(path)
    env = make_task_env(state["config"], 1)
    frame = env.reset()[0]
    with torch.no_grad():
        for mode in robot.modes:
            action, _ = robot.act(frame_sensors(frame), mode=mode)
            assert action.shape == env.action_spec.shape[-1:] and np.isfinite(action).all() and (np.abs(action) <= 1).all(), mode


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_no_binary_is_committed_twice():
    # results/ is in git: recipes/ship.py moves the shipped seed's file up instead of copying it.
    by_hash: dict[str, list[str]] = {}
    for path in FILES:
        by_hash.setdefault(sha256(path), []).append(str(path.relative_to(REPO)))
    assert not [paths for paths in by_hash.values() if len(paths) > 1]


RECORDS = sorted((REPO / "results").rglob("shipped.json"))


@pytest.mark.parametrize("record", RECORDS, ids=lambda p: str(p.parent.relative_to(REPO / "results")))
def test_the_shipped_seed_reads_the_one_shipped_file(record):
    shipped = json.loads(record.read_text())
    if "shipped_from" in shipped:
        # A file shipped here from another study (ship.py --to): that study's seed path reads it, and its record
        # says it went here.
        source = record.parent / shipped["shipped_from"]
        assert sha256(record.parent / "policy.pt") == shipped["sha256"] and not source.exists()
        assert resolve_deploy_file(source).resolve() == (record.parent / "policy.pt").resolve()
        left = json.loads((source.parent.parent / "shipped.json").read_text())
        assert (source.parent.parent / left["shipped_to"]).resolve() == (record.parent / "policy.pt").resolve()
        return
    algo_dir, seed_dir = record.parent, record.parent / f"seed{shipped['seed']}"
    target = algo_dir / shipped.get("shipped_to", "policy.pt")
    assert sha256(target) == shipped["sha256"]
    assert (seed_dir / "eval.json").is_file() and not (seed_dir / "policy.pt").exists()
    assert resolve_deploy_file(seed_dir / "policy.pt").resolve() == target.resolve()


def test_every_recorded_seed_of_a_shipped_algorithm_still_reads():
    # The deployment tables and studies record the file each evaluation read (eval.json's checkpoint,
    # results/<...>/<algo>/seed<k>/policy.pt): re-running their commands needs each seed of an algorithm
    # with a shipped.json to resolve to a file, the shipped seed's (moved up) included.
    recorded = set()
    for path in (REPO / "results").rglob("eval.json"):
        checkpoint = json.loads(path.read_text()).get("checkpoint")
        if isinstance(checkpoint, str) and (REPO / checkpoint).parent.parent.joinpath("shipped.json").is_file():
            recorded.add(checkpoint)
    shipped_seeds = {c for c in recorded if not (REPO / c).exists()}
    assert len(recorded) > 50 and len(shipped_seeds) >= 7, (len(recorded), len(shipped_seeds))
    missing = sorted(c for c in recorded if not resolve_deploy_file(REPO / c).is_file())
    assert not missing, missing[:5]
