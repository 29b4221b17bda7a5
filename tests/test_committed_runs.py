"""Each committed training run is what its docs/RESULTS.md command composes today.

A run folder under results/ keeps the resolved configuration it trained with
(``config.yaml``). RESULTS gives, for every table and figure, the command that
made those runs. These tests compose that command with this checkout's
``recipes/config`` (the same composition the recipe does) and compare it, key by
key, with each committed run's configuration. A default changed since a run was
trained (a baseline moved to its paper's settings, a renamed option) fails here
until the command in RESULTS names what the run used, so the commands there stay
the ones that reproduce the committed runs. Options added after a run was trained
are absent from its ``config.yaml`` and take their neutral defaults; that the
training code computes the same run as it did then is checked by short runs at
the campaigns' commits (docs/studies/default_run.md), not here.
"""

from __future__ import annotations

import functools
import re
from pathlib import Path
from typing import Any

import pytest
import yaml

from bcf_trl.config.recipe import recipe_config

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "results"

# Keys that do not change what is computed on one CPU thread: whether the process shows progress or plots,
# whether it resumed (a budget's later phase resumes its predecessor), and the device, "auto" on the CPU hosts
# the runs were made on. A run's thread count does change the arithmetic, so it is checked on its own (every
# committed run used one torch thread).
NOT_COMPUTED = {"progress", "plot", "device", "threads", "resume"}

NAV_CAMPAIGN = "collector.total_frames=20000 eval.every_frames=5000 eval.episodes=20 checkpoint_every=5000"
PANDA_CAMPAIGN = "collector.total_frames=10000 eval.every_frames=2500 eval.episodes=20 checkpoint_every=2500"
PANDA_LONG = "eval.every_frames=5000 eval.episodes=20 checkpoint_every=5000"
NAV_ABLATION = "collector.total_frames=10000 eval.every_frames=2500 eval.episodes=20 checkpoint_every=2500"
NAV_SWITCH = (
    "collector.total_frames=20000 eval.every_frames=1000 eval.episodes=20 checkpoint_every=1000 env.arena_file=cluttered "
    "env.switch_arena_at_frames=10000 snapshot_at_frames=[10000,10500,11000,12500,15000,20000]"
)
# SAC and residual RL trained before the baselines moved to their papers' settings (RESULTS §1) keep BCF's shared
# settings; RESULTS' commands for those runs name them.
NAV_SAC_SHARED = "optim.batch_size=100 optim.lr=0.001 optim.n_steps=10 optim.target_entropy=-7"
PANDA_SAC_SHARED = "optim.batch_size=100 optim.n_steps=10 optim.target_entropy=-7"
PANDA_RESIDUAL_SHARED = "optim.n_steps=10"
# Reacher BCF runs trained before the reacher's deployment default (deployment_env/panda.yaml) scored their final
# evaluation as they trained; these overrides make today's command do the same (the training is unchanged).
AS_TRAINED = "deployment.fusion=null deployment.share_reduce=null deployment.ood_gate=null"
# The 50k/110k defaults trained when the default was the product with the pooled share and the floor (no blend yet).
PRODUCT_DEPLOYMENT = "deployment.fusion=null"
# Options a run's config.yaml lacks were off when it trained; where one of these is on in today's command it
# changes what a BCF run's eval.json scores (other algorithms deploy as they trained).
OFF_WHEN_ABSENT = ("deployment.fusion", "deployment.share_reduce", "deployment.ood_gate", "deployment.novelty_gate")

BASELINES = ("sac", "residual", "kl", "corerl", "mcf", "ibrl", "cheq")

# (run folders, relative to results/, with {k} the seed; the command's overrides; where RESULTS gives it)
CASES: list[tuple[str, str, str]] = [
    *[(f"nav/{a}/seed{{k}}", f"env=nav algo={a} seed={{k}} {NAV_CAMPAIGN}", "§1") for a in ("bcf", *BASELINES)],
    ("panda/bcf/seed{k}", f"env=panda algo=bcf seed={{k}} {PANDA_CAMPAIGN} {AS_TRAINED}", "§2.2"),
    *[(f"panda/{a}/seed{{k}}", f"env=panda algo={a} seed={{k}} {PANDA_CAMPAIGN}", "§2.2") for a in BASELINES],
    # §2.3: BCF to 110k frames in phases (the last: the behaviour term off from 80k), residual RL and SAC as long
    ("panda/budget_110k/bcf_bc0/seed{k}", f"env=panda seed={{k}} collector.total_frames=110000 {PANDA_LONG} algo.bc_weight=0.0 {AS_TRAINED}", "§2.3"),
    ("panda/budget_110k/residual/seed{k}", f"env=panda algo=residual seed={{k}} collector.total_frames=110000 {PANDA_LONG} {PANDA_RESIDUAL_SHARED}", "§2.3"),
    ("panda/budget_110k/sac/seed{k}", f"env=panda algo=sac seed={{k}} collector.total_frames=110000 {PANDA_LONG} {PANDA_SAC_SHARED}", "§2.3"),
    ("panda/budget_80k/bcf_bc0.1/seed{k}", f"env=panda seed={{k}} collector.total_frames=80000 {PANDA_LONG} algo.bc_weight=0.1 {AS_TRAINED}", "§2.3"),
    # seed 0 of the 50k budget is the 10k campaign's run resumed at its evaluation period (RESULTS §2.3)
    ("panda/budget_50k/bcf/seed0", f"env=panda seed=0 collector.total_frames=50000 eval.every_frames=2500 eval.episodes=20 checkpoint_every=2500 {AS_TRAINED}", "§2.3"),
    *[(f"panda/budget_50k/bcf/seed{k}", f"env=panda seed={k} collector.total_frames=50000 {PANDA_LONG} {AS_TRAINED}", "§2.3") for k in (1, 2)],
    ("panda/confidence/default_50k/bcf/seed{k}", f"env=panda seed={{k}} collector.total_frames=50000 {PANDA_LONG} {PRODUCT_DEPLOYMENT}", "§5.2"),
    ("panda/confidence/default_110k/bcf/seed{k}", f"env=panda seed={{k}} collector.total_frames=110000 {PANDA_LONG} {PRODUCT_DEPLOYMENT}", "§5.2"),
    ("panda/confidence/blend_max_50k/bcf/seed{k}", f"env=panda seed={{k}} collector.total_frames=50000 {PANDA_LONG} fusion=blend share_reduce=max {AS_TRAINED}", "§5.2"),
    ("nav/confidence/blend_max_20k/bcf/seed{k}", f"env=nav seed={{k}} {NAV_CAMPAIGN} fusion=blend share_reduce=max", "§5.2"),
    # §5.1: the critics' disagreement, read from a full checkpoint of nav seed 0 trained again at the defaults
    ("nav/confidence/critics/run_seed0", f"env=nav seed=0 {NAV_CAMPAIGN}", "§5.1"),
    # §3: the ablations on navigation
    *[(f"nav/ablations/sigma_d/bcf_sd{sd}/seed{{k}}", f"env=nav prior.sigma_d={sd} seed={{k}} {NAV_ABLATION}", "§3.1")
      for sd in ("0.1", "0.25", "0.5", "1.0", "2.0")],
    *[(f"nav/ablations/prior_competence/bcf_{p}/seed{{k}}", f"env=nav prior={p} seed={{k}} {NAV_ABLATION}", "§3.2")
      for p in ("apf", "apf_classic", "p", "random")],
    ("nav/ablations/prior_competence/sac/seed{k}", f"env=nav algo=sac seed={{k}} {NAV_ABLATION} {NAV_SAC_SHARED}", "§3.2"),
    *[(f"nav/ablations/ensemble_size/bcf_m{m}/seed0", f"env=nav members={m} seed=0 {NAV_CAMPAIGN}", "§3.3") for m in (1, 3, 5)],
    *[(f"nav/ablations/arena_switch_{a}/bcf/seed{{k}}", f"env=nav algo=bcf seed={{k}} {NAV_SWITCH} env.switch_arena_file={a}", "§3.4")
      for a in ("corridors", "office")],
    *[(f"nav/ablations/arena_switch_{a}/sac/seed{{k}}", f"env=nav algo=sac seed={{k}} {NAV_SWITCH} env.switch_arena_file={a} {NAV_SAC_SHARED}", "§3.4")
      for a in ("corridors", "office")],
]


def flat(node: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(node, dict):
        return {prefix[:-1]: node}
    out: dict[str, Any] = {}
    for key, value in node.items():
        out.update(flat(value, f"{prefix}{key}."))
    return out


def run_folders(pattern: str) -> list[tuple[Path, int]]:
    if "{k}" not in pattern:
        seed = int(re.search(r"seed(\d+)$", pattern).group(1))
        return [(RESULTS / pattern, seed)] if (RESULTS / pattern / "config.yaml").exists() else []
    found = []
    for path in sorted((RESULTS / pattern.replace("{k}", "*")).parent.glob(Path(pattern.replace("{k}", "*")).name)):
        if (path / "config.yaml").exists():
            found.append((path, int(re.search(r"seed(\d+)$", path.name).group(1))))
    return found


@functools.lru_cache(maxsize=None)
def composed_without_seed(command: str) -> dict[str, Any]:
    """The flat configuration a command composes (the seeds of one case share it)."""
    tokens = command.split()
    groups = dict(t.split("=", 1) for t in tokens if t.startswith(("env=", "algo=")))
    others = [t for t in tokens if not t.startswith(("env=", "algo="))]
    return flat(recipe_config(algo=groups.get("algo", "bcf"), env=groups["env"], overrides=others))


RUNS = [(folder, command.format(k=seed), where) for pattern, command, where in CASES for folder, seed in run_folders(pattern)]


def test_every_case_names_committed_runs():
    empty = [pattern for pattern, _, _ in CASES if not run_folders(pattern)]
    assert not empty, f"no committed run folder matches {empty}"
    assert len(RUNS) >= 100


@pytest.mark.parametrize("folder, command, where", RUNS, ids=[str(f.relative_to(RESULTS)) for f, _, _ in RUNS])
def test_the_results_command_composes_the_committed_configuration(folder: Path, command: str, where: str):
    committed = flat(yaml.safe_load((folder / "config.yaml").read_text()))
    seed = next(int(t.split("=", 1)[1]) for t in command.split() if t.startswith("seed="))
    composed = {**composed_without_seed(" ".join(t for t in command.split() if not t.startswith("seed="))), "seed": seed}
    changed = {
        key: (value, composed.get(key, "<no such key>"))
        for key, value in committed.items()
        if key not in NOT_COMPUTED and composed.get(key, "<no such key>") != value
    }
    switched_on = {
        key: composed[key]
        for key in OFF_WHEN_ABSENT
        if committed["algo.name"] == "bcf" and key not in committed and composed.get(key) is not None
    }
    assert not changed, f"RESULTS {where}: the command composes, key: (committed, composed): {changed}"
    assert not switched_on, f"RESULTS {where}: the command switches on what the run trained without: {switched_on}"
    assert committed["threads"] == 1, f"{folder}: trained on {committed['threads']} threads"


def test_results_names_the_settings_the_older_sac_and_residual_runs_trained_with():
    text = (REPO / "docs" / "RESULTS.md").read_text()
    for settings in (NAV_SAC_SHARED, f"SHARED='{PANDA_SAC_SHARED}'", f"SHARED='{PANDA_RESIDUAL_SHARED}'"):
        assert settings in text, f"docs/RESULTS.md does not give {settings!r}"


def test_results_names_how_the_reacher_runs_before_the_deployment_default_deployed():
    text = (REPO / "docs" / "RESULTS.md").read_text()
    assert f"AS_TRAINED='{AS_TRAINED}'" in text
    assert f"collector.total_frames=50000 {PRODUCT_DEPLOYMENT}" in text
