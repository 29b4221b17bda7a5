"""The tables of docs/RESULTS.md and the README (and of the confidence study, which RESULTS summarises) against the
committed files they summarise.

Every checked number is recomputed here from the files the table's command wrote: a deployment cell's ``eval.json``
(one per deploy file, set and seed, written by ``recipes/evaluate.py`` through ``recipes/deploy_table.py``), a
run's final ``eval.json`` and its ``metrics.csv`` (training failures), a measurement's JSON (the AUROC table, the
oracle). Means and stds over seeds (population std, as the tables print) are computed with numpy, not through
``bcf_trl.reports``. A printed value must equal the recomputed one at the digits printed, so a row edited by hand, a
ratio of rounded values, or a cell replaced without its table fails here. The timings of §4 are machine-dependent
and are not checked.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
RESULTS = (REPO / "docs" / "RESULTS.md").read_text()
README = (REPO / "README.md").read_text()
CONFIDENCE_STUDY = (REPO / "docs" / "studies" / "confidence.md").read_text()
SEEDS = (0, 1, 2)
NUMBER = re.compile(r"-?\d+\.\d+|-?\d+")


def table_after(text: str, marker: str) -> list[list[str]]:
    """The body rows (cells stripped of bold) of the first markdown table after ``marker`` (or headed by it)."""
    start = text.rindex("\n", 0, text.index(marker)) + 1  # the marker's line: a table's header, or text before one
    rows, seen_table = [], False
    for line in text[start:].splitlines():
        if line.startswith("|"):
            seen_table = True
            cells = [c.strip().replace("**", "") for c in line.strip().strip("|").split("|")]
            if not set("".join(cells)) <= set("-: "):  # not the |---| rule
                rows.append(cells)
        elif seen_table:
            break
    return rows[1:]  # without the header


def cell_values(root: Path, algo: str, mode: str, region: str, seeds: tuple[int, ...] = SEEDS) -> list[dict]:
    """The ``mode`` metrics of each seed's cell (the prior's cells are evaluated once, without a seed)."""
    if algo.startswith("prior"):
        paths = [root / algo / region / "eval.json"]
    else:
        paths = [root / algo / f"seed{k}" / region / "eval.json" for k in seeds]
    return [json.loads(p.read_text())["modes"][mode] for p in paths]


def stats(values: list[dict], key: str) -> tuple[float, float] | None:
    """Mean and population std over the cells that have ``key`` finite (no successful episode: no step count)."""
    data = np.array([v[key] for v in values if v.get(key) is not None], dtype=np.float64)
    data = data[np.isfinite(data)]
    return (float(data.mean()), float(data.std())) if data.size else None


def assert_printed(printed: str, value: float, what: str) -> None:
    decimals = len(printed.split(".")[1]) if "." in printed else 0
    assert abs(float(printed) - value) <= 0.5 * 10.0**-decimals + 1e-9, f"{what}: printed {printed}, cells give {value:.6f}"


def check_mean_std(text: str, values: list[dict], key: str, what: str) -> None:
    """``text`` is ``mean ± std`` (several seeds) or ``mean`` (one cell) or ``–`` (no value)."""
    found = stats(values, key)
    if text in ("–", "-"):
        assert found is None, f"{what}: printed –, cells give {found}"
        return
    numbers = NUMBER.findall(text)
    assert found is not None, f"{what}: printed {text}, the cells have no {key}"
    assert_printed(numbers[0], found[0], f"{what} mean")
    if "±" in text:
        assert_printed(numbers[1], found[1], f"{what} std")


def check_slashed(text: str, values: list[dict], keys: tuple[str, ...], what: str, sep: str = "/") -> None:
    """``a / b / c`` (or ``a, b, c`` with ``sep``): one printed value (or ``mean ± std``) per key."""
    parts = [part.strip() for part in text.split(sep)]
    assert len(parts) == len(keys), f"{what}: {text!r} has {len(parts)} values, expected {keys}"
    for printed, key in zip(parts, keys):
        check_mean_std(printed, values, key, f"{what} {key}")


def check_ratio_to_rrmc(printed: str, values: list[dict], region: str, what: str) -> None:
    """``printed`` (``1.10`` or ``1.10x``) is the cells' mean manipulability over RRMC's in the campaign's ``region``."""
    rrmc = cell_values(PANDA, "prior", "prior", region)[0]["manipulability_mean"]
    assert_printed(printed.rstrip("x"), stats(values, "manipulability_mean")[0] / rrmc, f"{what} × RRMC")


def run_modes(runs: Path, seeds: tuple[int, ...] = SEEDS) -> list[dict]:
    """Each seed's final training-time evaluation, ``runs/seed<k>/eval.json``: mode -> metrics."""
    return [json.loads((runs / f"seed{k}" / "eval.json").read_text())["modes"] for k in seeds]


def metrics_rows(run: Path) -> list[dict[str, str]]:
    """A run's ``metrics.csv`` as one dict per row (empty strings where a row has no value)."""
    lines = (run / "metrics.csv").read_text().splitlines()
    return [dict(zip(lines[0].split(","), line.split(","))) for line in lines[1:]]


def training_failures(runs: Path, columns: tuple[str, ...], seeds: tuple[int, ...] = SEEDS) -> list[dict]:
    """Per seed, the episodes that ended in a failure while the run collected its frames (its metrics.csv)."""
    return [{"failures": sum(float(row[c]) for row in metrics_rows(runs / f"seed{k}") for c in columns if row[c])}
            for k in seeds]


# ---------------------------------------------------------------- navigation

NAV = REPO / "results" / "nav" / "deployment"
NAV_NAMES = {"prior (apf)": ("prior", "prior"), "prior (potential field)": ("prior", "prior"),
             "policy alone": ("bcf", "policy"), "BCF's policy alone": ("bcf", "policy"), "BCF": ("bcf", "bcf"),
             "best baseline (CORE-RL)": ("corerl", "policy")}


def check_nav_row(row: list[str], with_steps: bool) -> None:
    region, controller = row[0], row[1]
    algo, mode = NAV_NAMES.get(controller, (controller, "policy"))
    values = cell_values(NAV, algo, mode, region)
    what = f"nav {region} {controller}"
    check_mean_std(row[2], values, "spl", f"{what} SPL")
    check_mean_std(row[3], values, "success_rate", f"{what} success")
    check_mean_std(row[4], values, "collision_rate", f"{what} collisions")
    if with_steps:
        if row[5] == "–":
            assert stats(values, "steps_mean") is None, f"{what}: printed no steps"
        else:
            mean, std = (float(x) for x in row[5].split("/"))
            assert round(stats(values, "steps_mean")[0]) == mean, f"{what} steps mean"
            assert round(stats(values, "steps_std")[0]) == std, f"{what} steps std"


@pytest.mark.parametrize("marker", ["Table 1, the paper's simulation table on our arenas:",
                                    "Table 2, every baseline's deployed controller on the same episodes:"])
def test_results_navigation_deployment_tables_are_the_committed_cells(marker):
    rows = table_after(RESULTS, marker)
    assert len(rows) >= 6
    for row in rows:
        check_nav_row(row, with_steps=True)


def test_readme_navigation_table_is_the_committed_cells():
    rows = table_after(README, "**Navigation**: 20 000 training frames per run")
    assert len(rows) == 8
    for row in rows:
        check_nav_row(row, with_steps=False)


# ---------------------------------------------------------------- the reacher

PANDA = REPO / "results" / "panda" / "deployment"
PANDA_NAMES = {"RRMC (prior)": ("prior", "prior"), "MMC (reference)": ("prior_mmc", "prior"),
               "policy alone": ("bcf", "policy"), "BCF": ("bcf", "bcf"), "BCF, the deployment default": ("bcf_default", "bcf")}


@pytest.mark.parametrize("marker", ["Table 1, the paper's reacher table on our regions:",
                                    "Table 2, every baseline's deployed controller on the same goals:"])
def test_results_reacher_deployment_tables_are_the_committed_cells(marker):
    rows = table_after(RESULTS[RESULTS.index("### 2.2"):], marker)
    assert len(rows) >= 12
    for row in rows:
        region, controller = row[0].split()[0], row[1]
        algo, mode = PANDA_NAMES.get(controller, (controller, "policy"))
        values = cell_values(PANDA, algo, mode, region)
        what = f"panda {region} {controller}"
        for text, key in zip(row[2:7], ("manipulability_mean", "final_manipulability_mean", "success_rate",
                                        "collision_rate", "joint_limit_rate")):
            check_mean_std(text, values, key, f"{what} {key}")


def test_a_changed_cell_is_caught():
    """The check itself: a printed value one unit off in its last digit fails."""
    values = [{"spl": 0.8027}, {"spl": 0.8050}, {"spl": 0.8012}]
    check_mean_std("0.803 ± 0.002", values, "spl", "spl")
    with pytest.raises(AssertionError, match="spl mean"):
        check_mean_std("0.804 ± 0.002", values, "spl", "spl")
    with pytest.raises(AssertionError, match="spl std"):
        check_mean_std("0.803 ± 0.001", values, "spl", "spl")


# ---------------------------------------------------------------- the reacher to 110k frames

LONG = REPO / "results" / "panda" / "budget_110k"
LONG_NAMES = {"BCF": ("deployment_baselines", "bcf_bc0", "bcf"),
              "BCF's policy alone": ("deployment_baselines", "bcf_bc0", "policy"),
              "BCF at `deploy_sigma_d=0.2`": ("deployment_sigma_d_0.2_3seeds", "bcf_bc0", "bcf"),
              "BCF, the deployment default": ("deployment_default", "bcf_bc0", "bcf"),
              "residual RL": ("deployment_baselines", "residual", "policy"),
              "SAC": ("deployment_baselines", "sac", "policy")}


@pytest.mark.parametrize("text, marker", [(RESULTS, "BCF's rows are those of `deployment_3seeds`"),
                                          (README, "**Panda reacher**: RRMC as the prior")])
def test_reacher_110k_deployment_tables_are_the_committed_cells(text, marker):
    rows = table_after(text, marker)
    assert len(rows) >= 10
    for row in rows:
        region, controller = row[0], row[1]
        folder, algo, mode = LONG_NAMES[controller]
        values = cell_values(LONG / folder, algo, mode, region)
        what = f"panda 110k {region} {controller}"
        check_mean_std(row[2], values, "success_rate", f"{what} success")
        manipulability, ratio = re.match(r"(.*) \((.*)\)", row[3]).groups()
        check_mean_std(manipulability, values, "manipulability_mean", f"{what} manipulability")
        check_ratio_to_rrmc(ratio, values, region, what)
        check_slashed(row[4], values, ("collision_rate", "joint_limit_rate"), what)


# ---------------------------------------------------------------- the training summaries

@pytest.mark.parametrize("env, marker, quality, failures", [
    ("nav", "| algorithm (deployed mode) | success | SPL | SPL − prior", "spl", ("train/collisions",)),
    ("panda", "| algorithm (deployed mode) | success | manipulability | × RRMC",
     "manipulability_mean", ("train/collisions", "train/joint_limits")),
])
def test_results_campaign_summaries_are_the_committed_runs(env, marker, quality, failures):
    root = REPO / "results" / env
    rows = [row for row in table_after(RESULTS, marker) if not row[0].startswith(("prior", "mmc"))]
    assert len(rows) >= 8
    for row in rows:
        algo, mode = re.match(r"(\w+) \((.*)\)", row[0]).groups()
        mode = "policy" if mode == "policy alone" else mode
        values = [modes[mode] for modes in run_modes(root / algo)]
        what = f"{env} summary {row[0]}"
        check_mean_std(row[1], values, "success_rate", f"{what} success")
        check_mean_std(row[2], values, quality, f"{what} {quality}")
        if row[5] != "(same runs)":  # the failures column: "mean ± std (per 10k frames)"
            check_mean_std(row[5].split("(")[0].strip(), training_failures(root / algo, failures), "failures",
                           f"{what} failures in training")


# ---------------------------------------------------------------- the fusion step at deployment (§5.2)

SCREENS = REPO / "results" / "nav" / "confidence" / "deploy_screen"
NAV_SCREENS = {"product (today)": "product_mixture_none", "blend, one share (max)": "blend_mixture_max",
               "blend, action disagreement, per dimension": "blend_action_disagreement_none",
               "blend, action disagreement, max": "blend_action_disagreement_max",
               "blend, action disagreement, max, σ_d 0.1": "blend_action_disagreement_max_sigma_d_0.1",
               "blend, action-space mixture, max": "blend_action_mixture_max",
               "product, one share (pooled)": "product_mixture_pooled",
               "product, floor q90/q99": "ood_q90_q99_product_mixture_none",
               "blend, action disagreement, per dimension, floor q90/q99": "ood_q90_q99_blend_action_disagreement_none"}
BUDGET_50K = REPO / "results" / "panda" / "budget_50k"
REACHER_SCREENS = {"product (today, trained floor 0.5)": "deployment",
                   "blend, one share (max), trained floor 0.5": "deployment_blend_max",
                   "blend, action disagreement, max, `--deploy-sigma-d 0.1`": "deployment_blend_actdis_max_sigma_d_0.1",
                   "blend, action-space mixture (`action_mixture`), max, 30 goals": "deployment_blend_action_mixture_max",
                   "product, one share (REDUCE max)": "deployment_product_max",
                   "product, one share (REDUCE mean)": "deployment_product_mean",
                   "product, disagreement alone, one share (max)": "deployment_product_disagreement_max",
                   "product, one share (REDUCE pooled)": "deployment_product_pooled",
                   "product, one share (REDUCE task)": "deployment_product_task",
                   "product, pooled share, floor q90/q99": "deployment_product_pooled_ood_q90_q99",
                   "blend, pooled share, floor q90/q99 (the reacher's default deployment)": "deployment_default"}


def test_results_navigation_fusion_screens_are_the_committed_cells():
    # RESULTS summarises them in a sentence; the table is the study's.
    rows = table_after(CONFIDENCE_STUDY, "| BCF step | train: SPL / collisions | unseen: SPL / success / collisions |")
    assert len(rows) == len(NAV_SCREENS)
    for row in rows:
        folder = SCREENS / NAV_SCREENS[row[0]]
        for region, text, keys in (("train", row[1], ("spl", "collision_rate")),
                                   ("unseen", row[2], ("spl", "success_rate", "collision_rate"))):
            check_slashed(text, cell_values(folder, "bcf", "bcf", region), keys, f"nav screen {row[0]} {region}")


NOVELTY_SCREEN = {"30 episodes: product (today)": (SCREENS / "product_mixture_none", "bcf"),
                  "30 episodes: product, novelty q90/q99": (SCREENS / "novelty_q90_q99", "bcf"),
                  "50 episodes: policy alone": (SCREENS / "novelty_q90_q99_50ep", "policy"),
                  "50 episodes: product (today, RESULTS §1.2)": (NAV, "bcf"),
                  "50 episodes: product, novelty q90/q99": (SCREENS / "novelty_q90_q99_50ep", "bcf"),
                  "50 episodes: blend, novelty q90/q99": (SCREENS / "novelty_q90_q99_blend_50ep", "bcf")}


def test_navigation_novelty_screen_is_the_committed_cells():
    rows = table_after(CONFIDENCE_STUDY, "| BCF step, three shipped files | train: SPL / success / collisions |")
    assert [row[0] for row in rows] == list(NOVELTY_SCREEN)
    for row in rows:
        folder, mode = NOVELTY_SCREEN[row[0]]
        for region, text in (("train", row[1]), ("unseen", row[2])):
            check_slashed(text, cell_values(folder, "bcf", mode, region), ("spl", "success_rate", "collision_rate"),
                          f"novelty screen {row[0]} {region}")


def test_results_reacher_fusion_screens_are_the_committed_cells():
    rows = table_after(RESULTS, "| BCF step | train: success, manipulability | behind: success, joint limits |")
    assert len(rows) == len(REACHER_SCREENS)
    for row in rows:
        folder = BUDGET_50K / REACHER_SCREENS[row[0]]
        what = f"reacher screen {row[0]}"
        train = cell_values(folder, "bcf", "bcf", "train")
        success, ratio = (x.strip() for x in row[1].split(","))
        check_mean_std(success, train, "success_rate", f"{what} train success")
        check_ratio_to_rrmc(ratio, train, "train", what)
        check_slashed(row[2], cell_values(folder, "bcf", "bcf", "behind"), ("success_rate", "joint_limit_rate"),
                      f"{what} behind", sep=",")
        check_mean_std(row[3], cell_values(folder, "bcf", "bcf", "high"), "success_rate", f"{what} high success")


# ---------------------------------------------------------------- the navigation ablations (§3)

NAV_OUTCOME = ("spl", "success_rate", "collision_rate")


def test_results_sigma_d_deployment_table_is_the_committed_cells():
    root = REPO / "results" / "nav" / "ablations" / "sigma_d" / "deployment"
    rows = table_after(RESULTS, "| σ_d | training arenas: BCF SPL / success / collisions |")
    assert [row[0] for row in rows] == ["0.1", "0.25", "0.5", "1.0", "2.0"]
    for row in rows:
        algo = f"bcf_sd{row[0]}"
        for text, mode, region in zip(row[1:], ("bcf", "policy", "bcf", "policy"), ("train", "train", "unseen", "unseen")):
            check_slashed(text, cell_values(root, algo, mode, region, seeds=(0, 1)), NAV_OUTCOME, f"σ_d {row[0]} {region} {mode}")


def test_results_ensemble_size_deployment_columns_are_the_committed_cells():
    rows = table_after(RESULTS, "| M | final training-time SPL (BCF / policy) |")
    assert [row[0] for row in rows] == ["1", "3", "5", "10"]
    for row in rows:
        # M = 10 is the campaign's seed-0 run and its cells.
        root, algo = ((NAV, "bcf") if row[0] == "10" else
                      (REPO / "results" / "nav" / "ablations" / "ensemble_size" / "deployment", f"bcf_m{row[0]}"))
        check_slashed(row[3], cell_values(root, algo, "bcf", "train", seeds=(0,)), NAV_OUTCOME, f"M {row[0]} train")
        check_slashed(row[4], cell_values(root, algo, "bcf", "unseen", seeds=(0,)), NAV_OUTCOME, f"M {row[0]} unseen")
        check_slashed(row[5], cell_values(root, algo, "policy", "unseen", seeds=(0,)), ("success_rate", "collision_rate"),
                      f"M {row[0]} unseen policy alone")


# ---------------------------------------------------------------- which signal tells (§5.1)

CONFIDENCE = {"nav": "results/nav/confidence/bcf_20k.json", "reacher 50k": "results/panda/confidence/budget_50k.json",
              "reacher 110k": "results/panda/confidence/budget_110k.json"}
SIGNALS = {"pre-squash mixture std (the paper's)": "presquash_mixture_std",
           "pre-squash disagreement": "presquash_disagreement", "pre-squash own std": "presquash_own_std",
           "action-space mixture std": "action_mixture_std", "action-space disagreement": "action_disagreement",
           "prior's share of the product": "prior_share", "gap between policy and prior actions": "policy_prior_gap",
           "observation novelty (not the ensemble's)": "observation_novelty"}


def test_results_auroc_table_is_the_committed_measurements():
    rows = table_after(RESULTS, "| signal | nav: ood | nav: fails |")
    assert [row[0] for row in rows] == list(SIGNALS)
    measured = {task: json.loads((REPO / path).read_text()) for task, path in CONFIDENCE.items()}
    for row in rows:
        key = SIGNALS[row[0]]
        for (task, result), ood, fails in zip(measured.items(), row[1::2], row[2::2]):
            # ood: BCF's own trajectories; nav's one unseen set, the reacher's regions together (behind alone).
            if task == "nav":
                assert_printed(ood, result["ood"]["bcf"]["unseen"][key]["auroc"], f"{task} {key} ood")
            else:
                together, behind = NUMBER.findall(ood)
                assert_printed(together, result["ood"]["bcf"]["all"][key]["auroc"], f"{task} {key} ood")
                assert_printed(behind, result["ood"]["bcf"]["behind"][key]["auroc"], f"{task} {key} ood behind")
            per_state, per_episode = NUMBER.findall(fails)
            assert_printed(per_state, result["policy_fails"]["states"]["signals"][key]["auroc"], f"{task} {key} fails")
            assert_printed(per_episode, result["policy_fails"]["episodes"]["signals"][key]["auroc"], f"{task} {key} episodes")


GATES = {"nav 20k, q50/q95": SCREENS / "gate_q50_q95", "nav 20k, q90/q99": SCREENS / "gate_q90_q99",
         "nav 20k, q50/q95, a share per dimension": SCREENS / "gate_q50_q95_none",
         "reacher 50k, q50/q95": BUDGET_50K / "deployment_gate_q50_q95",
         "reacher 50k, q90/q99": BUDGET_50K / "deployment_gate_q90_q99",
         "reacher 50k, q50/q95, a share per joint": BUDGET_50K / "deployment_gate_q50_q95_none",
         "reacher 110k, q50/q95": LONG / "deployment_gate_q50_q95"}


def test_results_share_gate_table_is_the_committed_cells():
    rows = table_after(RESULTS, "| file, gate | train | unseen (nav) / behind (reacher) | high (reacher) |")
    assert sorted(row[0] for row in rows) == sorted(GATES)
    for row in rows:
        folder, what = GATES[row[0]], f"gate {row[0]}"
        algo = "bcf_bc0" if "110k" in row[0] else "bcf"
        if row[0].startswith("nav"):
            train, unseen = cell_values(folder, algo, "bcf", "train"), cell_values(folder, algo, "bcf", "unseen")
            spl, collisions = NUMBER.findall(row[1])
            check_mean_std(spl, train, "spl", f"{what} train SPL")
            check_mean_std(collisions, train, "collision_rate", f"{what} train collisions")
            spl, success, collisions = NUMBER.findall(row[2])
            for printed, key in ((spl, "spl"), (success, "success_rate"), (collisions, "collision_rate")):
                check_mean_std(printed, unseen, key, f"{what} unseen {key}")
            continue
        train = cell_values(folder, algo, "bcf", "train")
        success, ratio = re.match(r"(.*) at (.*)x", row[1]).groups()
        check_mean_std(success, train, "success_rate", f"{what} train success")
        check_ratio_to_rrmc(ratio, train, "train", what)
        behind = cell_values(folder, algo, "bcf", "behind")
        check_mean_std(row[2].split(",")[0].split(" (")[0].strip(), behind, "success_rate", f"{what} behind success")
        limits = re.search(r"joint limits (\d\.\d+)", row[2])
        if limits:
            check_mean_std(limits.group(1), behind, "joint_limit_rate", f"{what} behind joint limits")
        else:
            assert "no joint-limit end" in row[2] and stats(behind, "joint_limit_rate")[0] == 0, f"{what} joint limits"
        check_mean_std(row[3], cell_values(folder, algo, "bcf", "high"), "success_rate", f"{what} high success")


def test_results_reacher_110k_training_summary_is_the_committed_runs():
    rows = table_after(RESULTS, "| algorithm (deployed mode) | success at 110k | manipulability (× RRMC) |")
    names = {"BCF, the schedule (bcf)": ("bcf_bc0", "bcf"), "residual RL (policy)": ("residual", "policy"),
             "SAC (policy)": ("sac", "policy")}
    assert [row[0] for row in rows] == list(names)
    for row in rows:
        algo, mode = names[row[0]]
        runs = run_modes(LONG / algo)
        values = [modes[mode] for modes in runs]
        rrmc = np.mean([modes["prior"]["manipulability_mean"] for modes in runs])  # the runs' own 20 goals
        check_mean_std(row[1], values, "success_rate", f"110k {row[0]} success")
        manipulability, ratio = re.match(r"(.*) \((.*)\)", row[2]).groups()
        check_mean_std(manipulability, values, "manipulability_mean", f"110k {row[0]} manipulability")
        assert_printed(ratio, stats(values, "manipulability_mean")[0] / rrmc, f"110k {row[0]} × RRMC")
        failures = training_failures(LONG / algo, ("train/collisions", "train/joint_limits"))
        check_mean_std(row[4], failures, "failures", f"110k {row[0]} failures in training")


def test_results_sigma_d_training_table_is_the_committed_runs():
    root = REPO / "results" / "nav" / "ablations" / "sigma_d"
    rows = table_after(RESULTS, "| σ_d | BCF SPL | BCF success | policy alone SPL / success |")
    assert [row[0].split()[0] for row in rows] == ["0.1", "0.25", "0.5", "1.0", "2.0"]
    for row in rows:
        algo, what = f"bcf_sd{row[0].split()[0]}", f"σ_d {row[0]} training"
        runs = run_modes(root / algo, (0, 1))
        bcf, policy = [r["bcf"] for r in runs], [r["policy"] for r in runs]
        check_mean_std(row[1], bcf, "spl", f"{what} BCF SPL")
        check_mean_std(row[2], bcf, "success_rate", f"{what} BCF success")
        check_slashed(row[3], policy, ("spl", "success_rate"), f"{what} policy alone")
        check_mean_std(row[5], bcf, "prior_share_mean", f"{what} prior share")
        collisions = training_failures(root / algo, ("train/collisions",), (0, 1))
        check_mean_std(row[6], collisions, "failures", f"{what} collisions in training")


def test_results_prior_competence_table_is_the_committed_runs():
    root = REPO / "results" / "nav" / "ablations" / "prior_competence"
    rows = table_after(RESULTS, "| prior | prior alone SPL / success | BCF SPL / success |")
    folders = {"random": "bcf_random", "P-controller": "bcf_p", "apf_classic": "bcf_apf_classic", "APF": "bcf_apf"}
    assert [row[0] for row in rows] == [*folders, "none (SAC)"]
    for row in rows[:-1]:
        algo, what = folders[row[0]], f"prior {row[0]}"
        runs = run_modes(root / algo, (0, 1))
        check_slashed(row[1], [r["prior"] for r in runs], ("spl", "success_rate"), f"{what} prior alone")
        check_slashed(row[2], [r["bcf"] for r in runs], ("spl", "success_rate"), f"{what} BCF")
        check_slashed(row[3], [r["policy"] for r in runs], ("spl", "success_rate"), f"{what} policy alone")
        check_mean_std(row[4], [r["bcf"] for r in runs], "prior_share_mean", f"{what} prior share")
        check_mean_std(row[5], training_failures(root / algo, ("train/collisions",), (0, 1)), "failures",
                       f"{what} collisions in training")
        check_mean_std(row[6], [r["bcf"] for r in runs], "collision_rate", f"{what} final BCF collisions")
    sac = run_modes(root / "sac", (0, 1))
    check_slashed(rows[-1][3], [r["policy"] for r in sac], ("spl", "success_rate"), "SAC policy")
    check_mean_std(rows[-1][5], training_failures(root / "sac", ("train/collisions",), (0, 1)), "failures",
                   "SAC collisions in training")


def test_results_arena_switch_table_is_the_committed_runs():
    """Success at the last evaluation before the switch (9k), the first after it (10k) and 10k frames on (20k)."""
    rows = table_after(RESULTS, "| switch at 10k frames | success before / at / 10k frames after the switch: BCF |")
    assert len(rows) == 6
    for row in rows:
        arena, algo, seed = re.match(r"cluttered → (\w+), (\w+), seed (\d)", row[0]).groups()
        algo = algo.lower()
        run = REPO / "results" / "nav" / "ablations" / f"arena_switch_{arena}" / algo / f"seed{seed}"
        table = metrics_rows(run)
        evals = {int(r["frames"]): r for r in table if r.get("eval/policy/success_rate")}
        modes = ("bcf", "policy", "prior") if algo == "bcf" else ("policy",)
        for text, mode in zip(row[1:], modes):
            printed = NUMBER.findall(text)
            for value, frames in zip(printed, (9000, 10000, 20000)):
                assert_printed(value, float(evals[frames][f"eval/{mode}/success_rate"]), f"{row[0]} {mode} at {frames}")
        collisions = [float(r["train/collisions"]) for r in table if r.get("train/collisions")]
        frames = [int(r["frames"]) for r in table if r.get("train/collisions")]
        before = sum(c for c, f in zip(collisions, frames) if f <= 10000)
        after = sum(c for c, f in zip(collisions, frames) if f > 10000)
        assert row[-1] == f"{before:.0f} / {after:.0f}", f"{row[0]} training collisions: printed {row[-1]}, run {before:.0f} / {after:.0f}"


def test_results_navigation_ceiling_is_the_committed_oracle():
    section = RESULTS[RESULTS.index("### 5.3 The navigation ceiling"):RESULTS.index("## 6.")]
    spl_train, spl_unseen = re.search(r"SPL \*\*(\d\.\d+)\*\* on the training arenas and \*\*(\d\.\d+)\*\* unseen", section).groups()
    for printed, region in ((spl_train, "train"), (spl_unseen, "unseen")):
        oracle = json.loads((REPO / "results" / "nav" / "oracle" / region / "eval.json").read_text())["modes"]["oracle"]
        assert_printed(printed, oracle["spl"], f"oracle {region} SPL")
        assert oracle["success_rate"] == 1.0 and oracle["collision_rate"] == 0.0  # "every episode reached, no collision"
    apf = re.search(r"APF: (\d\.\d+) and (\d\.\d+)", section).groups()
    for printed, region in zip(apf, ("train", "unseen")):
        assert_printed(printed, cell_values(NAV, "prior", "prior", region)[0]["spl"], f"APF {region} SPL")


def test_results_reacher_budget_table_is_the_committed_cells():
    """Each budget's deployment (trained floor) and the same files at a tighter floor: success and × RRMC."""
    panda = REPO / "results" / "panda"
    sources = {  # budget -> (its cells, the algo folder, the tighter floor's cells)
        "10k frames": (panda / "deployment", "bcf", panda / "deployment_sigma_d" / "0.3"),
        "50k frames": (panda / "budget_50k" / "deployment", "bcf", panda / "budget_50k" / "deployment_sigma_d_0.1"),
        "80k, term 0.1 from 50k": (panda / "budget_80k" / "deployment_3seeds", "bcf_bc0.1",
                                   panda / "budget_80k" / "deployment_sigma_d_0.1_3seeds"),
        "110k, term 0 from 80k": (LONG / "deployment_3seeds", "bcf_bc0", LONG / "deployment_sigma_d_0.2_3seeds"),
    }
    rows = table_after(RESULTS, "| budget | train: BCF success, × RRMC | behind: BCF success, × RRMC |")
    assert [row[0] for row in rows] == list(sources)
    for row in rows:
        trained, algo, tighter = sources[row[0]]

        def check(text: str, folder: Path, region: str, what: str) -> None:
            values = cell_values(folder, algo, "bcf", region)
            success, ratio = (x.strip() for x in text.split(","))
            check_mean_std(success, values, "success_rate", f"{what} success")
            check_ratio_to_rrmc(ratio, values, region, what)

        check(row[1], trained, "train", f"{row[0]} train")
        check(row[2], trained, "behind", f"{row[0]} behind")
        floor = re.match(r"σ_d [\d.]+: (.*?)(?: \(train (.*)\))?$", row[3])
        check(floor.group(1), tighter, "behind", f"{row[0]} behind, tighter floor")
        if floor.group(2):
            check(floor.group(2), tighter, "train", f"{row[0]} train, tighter floor")


def test_results_training_under_one_share_table_is_the_committed_cells():
    """Both columns: the default's campaign cells and the cells of the runs trained under the blend with one share."""
    rows = table_after(RESULTS, "| | default (product, a share per joint) | trained under the blend, one share (max) |")
    assert len(rows) == 5
    panda, nav = REPO / "results" / "panda", REPO / "results" / "nav"
    folders = ((BUDGET_50K / "deployment", NAV), (panda / "confidence" / "blend_max_50k" / "deployment",
                                                  nav / "confidence" / "blend_max_20k" / "deployment"))
    for column, (reacher, navigation) in zip((1, 2), folders):
        cells = {region: cell_values(reacher, "bcf", "bcf", region) for region in ("train", "behind", "high")}
        success, ratio = (x.strip() for x in rows[0][column].split(","))
        check_mean_std(success, cells["train"], "success_rate", f"column {column} reacher train success")
        check_ratio_to_rrmc(ratio, cells["train"], "train", f"column {column}")
        check_slashed(rows[1][column], cells["behind"], ("success_rate", "joint_limit_rate"), f"column {column} behind",
                      sep=",")
        check_mean_std(rows[2][column], cells["high"], "success_rate", f"column {column} high success")
        for row, region, keys in ((rows[3], "train", ("spl", "collision_rate")),
                                  (rows[4], "unseen", ("spl", "success_rate", "collision_rate"))):
            check_slashed(row[column], cell_values(navigation, "bcf", "bcf", region), keys, f"column {column} nav {region}",
                          sep=",")


def test_default_to_110k_table_is_the_committed_cells():
    rows = table_after(CONFIDENCE_STUDY, "| reacher, seeds 0-2 trained again, the deployment default |")
    folders = {"50k frames": REPO / "results" / "panda" / "confidence" / "default_50k" / "deployment",
               "110k frames": REPO / "results" / "panda" / "confidence" / "default_110k" / "deployment"}
    assert [row[0] for row in rows] == list(folders)
    for row in rows:
        cells = {region: cell_values(folders[row[0]], "bcf", "bcf", region, seeds=(0, 1, 2)) for region in ("train", "behind", "high")}
        success, ratio = (x.strip() for x in row[1].split(","))
        check_mean_std(success, cells["train"], "success_rate", f"{row[0]} train success")
        check_ratio_to_rrmc(ratio, cells["train"], "train", row[0])
        check_slashed(row[2], cells["behind"], ("success_rate", "joint_limit_rate"), f"{row[0]} behind", sep=",")
        check_mean_std(row[3], cells["high"], "success_rate", f"{row[0]} high success")


def test_results_default_trained_again_table_is_the_committed_cells():
    """The committed 50k files and the runs trained again from scratch, seeds 0-2, under the deployment default
    (the study's table; RESULTS §5.2 quotes it)."""
    rows = table_after(CONFIDENCE_STUDY, "| reacher 50k, seeds 0-2, the deployment default |")
    assert len(rows) == 2
    folders = (BUDGET_50K / "deployment_default", REPO / "results" / "panda" / "confidence" / "default_50k" / "deployment")
    for row, folder in zip(rows, folders):
        cells = {region: cell_values(folder, "bcf", "bcf", region) for region in ("train", "behind", "high")}
        success, ratio = (x.strip() for x in row[1].split(","))
        check_mean_std(success, cells["train"], "success_rate", f"{row[0]} train success")
        check_ratio_to_rrmc(ratio, cells["train"], "train", row[0])
        check_slashed(row[2], cells["behind"], ("success_rate", "joint_limit_rate"), f"{row[0]} behind", sep=",")
        check_mean_std(row[3], cells["high"], "success_rate", f"{row[0]} high success")


def test_nav_behaviour_term_screen_table_is_the_committed_cells():
    """The study's one-seed screen of a weaker behaviour term late in training, against the default's seed-0 cells."""
    rows = table_after(CONFIDENCE_STUDY, "| seed 0, 50 episodes per set | train: BCF SPL / success / collisions (share) |")
    confidence = REPO / "results" / "nav" / "confidence"
    folders = [NAV, confidence / "bc_schedule_20k" / "deployment", confidence / "bc_schedule01_20k" / "deployment"]
    assert len(rows) == len(folders)
    for row, folder in zip(rows, folders):
        cells = {(region, mode): cell_values(folder, "bcf", mode, region, seeds=(0,))
                 for region in ("train", "unseen") for mode in ("bcf", "policy")}
        outcome, share = re.fullmatch(r"(.*) \((.*)\)", row[1]).groups()
        check_slashed(outcome, cells["train", "bcf"], NAV_OUTCOME, f"{row[0]} train bcf")
        assert_printed(share, cells["train", "bcf"][0]["prior_share_mean"], f"{row[0]} train share")
        check_slashed(row[2], cells["train", "policy"], NAV_OUTCOME, f"{row[0]} train policy")
        check_slashed(row[3], cells["unseen", "bcf"], NAV_OUTCOME, f"{row[0]} unseen bcf")
        check_slashed(row[4], cells["unseen", "policy"], NAV_OUTCOME, f"{row[0]} unseen policy")
