"""recipes/compare.py on a tiny budget: 2 algorithms x 2 seeds x 1000 frames -> the figure and the table."""

from __future__ import annotations

import csv
import hashlib
import json
import subprocess
import sys

import numpy as np
import pytest
import yaml

from test_baselines import FAST
from test_recipes import REPO, last_json

COMPARE = REPO / "recipes" / "compare.py"


def test_compare_writes_the_learning_curves_and_the_summary_table(tmp_path):
    overrides = [o for o in FAST if not o.startswith("eval.every_frames")] + ["eval.every_frames=500", "plot=false"]
    command = [sys.executable, str(COMPARE), "--env", "nav", "--algos", "bcf", "sac", "--seeds", "0", "1", "--frames", "1000", "--out", str(tmp_path), "--jobs", "2", "--", *overrides]
    proc = subprocess.run(command, capture_output=True, text=True, cwd=REPO, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = {row["algo"]: row for row in last_json(proc.stdout)}
    assert set(rows) == {"bcf", "sac", "prior"}
    png = tmp_path / "compare_nav.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = (tmp_path / "compare_nav.md").read_text()
    assert table.startswith("| algo |") and all(f"| {name} |" in table for name in rows)

    for algo, mode in (("bcf", "bcf"), ("sac", "policy")):
        folders = [tmp_path / algo / f"seed{seed}" for seed in (0, 1)]
        finals = [json.loads((f / "eval.json").read_text())["modes"][mode] for f in folders]
        success = np.array([s["success_rate"] for s in finals])
        assert rows[algo]["mode"] == mode and rows[algo]["seeds"] == 2 and rows[algo]["frames"] == 1000
        assert np.isclose(rows[algo]["success_mean"], success.mean()) and np.isclose(rows[algo]["success_std"], success.std())
        assert np.isclose(rows[algo]["spl_mean"], np.mean([s["spl"] for s in finals]))
        prior = np.mean([json.loads((f / "eval.json").read_text())["modes"]["prior"]["success_rate"] for f in folders])
        assert np.isclose(rows[algo]["success_gain_over_prior"], success.mean() - prior)
        # Collisions during training: the sum of the logged counts, averaged over seeds.
        collisions = []
        for folder in folders:
            with (folder / "metrics.csv").open() as f:
                collisions.append(sum(float(r["train/collisions"]) for r in csv.DictReader(f) if r.get("train/collisions")))
        assert np.isclose(rows[algo]["training_failures_mean"], np.mean(collisions))
        assert np.isclose(rows[algo]["training_failures_per_10k_frames"], np.mean(collisions) / 1000 * 1e4)
        prior_spl = np.mean([json.loads((f / "eval.json").read_text())["modes"]["prior"]["spl"] for f in folders])
        assert np.isclose(rows[algo]["spl_gain_over_prior"], np.mean([s["spl"] for s in finals]) - prior_spl)
        # Frames to the prior's level: the first evaluation where the seeds' mean success reaches it.
        curves = []
        for folder in folders:
            with (folder / "metrics.csv").open() as f:
                curves.append({float(r["frames"]): float(r[f"eval/{mode}/success_rate"]) for r in csv.DictReader(f) if r.get(f"eval/{mode}/success_rate")})
        frames = sorted(set(curves[0]) & set(curves[1]))
        assert frames == [500.0, 1000.0]
        reached = [x for x in frames if np.mean([c[x] for c in curves]) >= rows["prior"]["success_mean"]]
        assert rows[algo]["frames_to_prior_level"] == (int(reached[0]) if reached else None)
        spl = []
        for folder in folders:
            with (folder / "metrics.csv").open() as f:
                spl.append({float(r["frames"]): float(r[f"eval/{mode}/spl"]) for r in csv.DictReader(f) if r.get(f"eval/{mode}/spl")})
        reached = [x for x in frames if np.mean([c[x] for c in spl]) >= rows["prior"]["spl_mean"]]
        assert rows[algo]["frames_to_prior_spl"] == (int(reached[0]) if reached else None)

    # The runs went through the launcher, two at a time: each is one torch thread.
    assert all(yaml.safe_load((tmp_path / a / f"seed{k}" / "config.yaml").read_text())["threads"] == 1 for a in ("bcf", "sac") for k in (0, 1))
    # Finished runs are not repeated: a second call leaves every run's files as they are and re-plots.
    finished = {p: p.stat().st_mtime_ns for p in tmp_path.glob("*/seed*/*") if p.is_file()}
    again = subprocess.run(command, capture_output=True, text=True, cwd=REPO, timeout=300)
    assert again.returncode == 0, again.stderr[-3000:]
    assert {p: p.stat().st_mtime_ns for p in finished} == finished
    assert last_json(again.stdout) == last_json(proc.stdout)


def test_a_failed_run_stops_the_comparison_with_one_line_naming_it(tmp_path):
    # The run fails on its override at once: the comparison names the run and the reason in one line.
    command = [sys.executable, str(COMPARE), "--env", "nav", "--algos", "sac", "--seeds", "0", "--frames", "1000", "--out", str(tmp_path), "--jobs", "2", "--", "optim.lrr=0.1"]
    proc = subprocess.run(command, capture_output=True, text=True, cwd=REPO, timeout=300)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: training failed: optim.lrr: unknown key"), proc.stderr
    assert not (tmp_path / "sac").exists()  # the sweep is checked before any run starts
    bad_jobs = subprocess.run([*command[:-4], "--jobs", "0"], capture_output=True, text=True, cwd=REPO, timeout=60)
    assert bad_jobs.returncode == 2 and bad_jobs.stderr.strip() == "error: --jobs: must be >= 1, got 0"


@pytest.mark.parametrize("root, references", [
    ("results/nav", {}),
    ("results/nav/ablations/sigma_d", {}),
    ("results/panda", {"mmc": "results/panda/reference/mmc/eval.json"}),
    ("results/panda/budget_110k", {"mmc": "results/panda/reference/mmc/eval.json"}),
])
def test_the_committed_campaigns_summaries_are_reproduced(root, references, tmp_path):
    """The aggregation over a campaign's folder writes the committed summary, table and JSON, byte for byte."""
    from bcf_trl.reports.compare import write_comparison

    written = write_comparison(REPO / root, tmp_path, {name: REPO / path for name, path in references.items()})
    for paths in written.values():
        for kind in ("table", "json"):
            assert paths[kind].read_text() == (REPO / root / "summary" / paths[kind].name).read_text(), (root, kind)


def test_the_shipped_seed_is_the_best_training_time_evaluation():
    from bcf_trl.reports.compare import shipped_run

    def run(seed, spl, success, algo="bcf"):
        return {"algo": algo, "seed": seed, "env": "nav", "deployed": "bcf", "eval": {"modes": {"bcf": {"spl": spl, "success_rate": success}, "policy": {"spl": 1.0, "success_rate": 1.0}}}}

    # The deployed mode's SPL decides (not the policy's), then success, then the lower seed.
    assert shipped_run([run(0, 0.80, 1.0), run(1, 0.85, 0.9), run(2, 0.84, 1.0)])["seed"] == 1
    assert shipped_run([run(0, 0.85, 0.9), run(1, 0.85, 1.0)])["seed"] == 1
    assert shipped_run([run(2, 0.85, 1.0), run(1, 0.85, 1.0)])["seed"] == 1
    with pytest.raises(ValueError, match="one algorithm"):
        shipped_run([run(0, 0.8, 1.0), run(1, 0.8, 1.0, algo="sac")])


def test_the_reachers_shipped_seed_reaches_first_and_is_well_conditioned_second():
    from bcf_trl.reports.compare import shipped_run

    def run(seed, manipulability, success):
        final = {"manipulability_mean": manipulability, "success_rate": success}
        return {"algo": "sac", "seed": seed, "env": "panda", "deployed": "policy", "eval": {"modes": {"policy": final}}}

    # A seed that never reaches loses to one that does, however well-conditioned its poses.
    assert shipped_run([run(0, 0.09, 0.0), run(1, 0.07, 0.5)])["seed"] == 1
    assert shipped_run([run(0, 0.07, 0.9), run(1, 0.08, 0.9), run(2, 0.075, 0.9)])["seed"] == 1


def _fake_run(folder, prior: str, seed: int, final: dict, prior_final: dict) -> None:
    """A run folder with one evaluation row: what a study of one algorithm with several priors writes."""
    import yaml

    folder.mkdir(parents=True)
    (folder / "config.yaml").write_text(yaml.safe_dump({"algo": {"name": "bcf"}, "prior": {"name": prior}, "seed": seed, "env": {"name": "nav"}}))
    columns = ["frames", "train/collisions", "time/frames_per_s"] + [f"eval/{m}/{k}" for m in ("bcf", "prior") for k in ("success_rate", "spl")]
    values = [1000, 2, 10.0, final["success_rate"], final["spl"], prior_final["success_rate"], prior_final["spl"]]
    (folder / "metrics.csv").write_text(",".join(columns) + "\n" + ",".join(map(str, values)) + "\n")
    (folder / "eval.json").write_text(json.dumps({"frames": 1000, "modes": {"bcf": final, "prior": prior_final}}))


def test_a_study_of_priors_is_grouped_by_folder_and_scored_against_each_groups_own_prior(tmp_path):
    from bcf_trl.reports.compare import find_runs, summarise

    for seed, (apf, p) in enumerate([(0.8, 0.5), (0.6, 0.3)]):
        _fake_run(tmp_path / "bcf_apf" / f"seed{seed}", "apf", seed, {"success_rate": 1.0, "spl": apf}, {"success_rate": 1.0, "spl": 0.7})
        _fake_run(tmp_path / "bcf_p" / f"seed{seed}", "p", seed, {"success_rate": 0.5, "spl": p}, {"success_rate": 0.25, "spl": 0.2})
    rows = {row["algo"]: row for row in summarise(find_runs(tmp_path))}
    assert set(rows) == {"bcf_apf", "bcf_p", "prior (apf)", "prior (p)"}
    assert np.isclose(rows["bcf_apf"]["spl_mean"], 0.7) and np.isclose(rows["bcf_apf"]["spl_gain_over_prior"], 0.0)
    assert np.isclose(rows["bcf_p"]["spl_mean"], 0.4) and np.isclose(rows["bcf_p"]["spl_gain_over_prior"], 0.2)
    assert np.isclose(rows["bcf_p"]["success_gain_over_prior"], 0.25) and rows["bcf_p"]["frames_to_prior_spl"] == 1000
    assert rows["bcf_apf"]["frames_to_prior_spl"] == 1000 and rows["bcf_apf"]["training_failures_mean"] == 2
    assert rows["prior (p)"]["spl_mean"] == 0.2 and rows["prior (apf)"]["spl_mean"] == 0.7


def test_bcf_rows_carry_the_policy_alone_on_the_same_final_evaluation(tmp_path):
    from bcf_trl.reports.compare import find_runs, summarise

    for seed, spl in enumerate((0.6, 0.8)):
        folder = tmp_path / "bcf" / f"seed{seed}"
        _fake_run(folder, "apf", seed, {"success_rate": 1.0, "spl": 0.7}, {"success_rate": 1.0, "spl": 0.7})
        final = json.loads((folder / "eval.json").read_text())
        final["modes"]["policy"] = {"success_rate": 0.5 + 0.5 * seed, "spl": spl}
        (folder / "eval.json").write_text(json.dumps(final))
    row = summarise(find_runs(tmp_path))[0]
    assert np.isclose(row["policy_alone_success_mean"], 0.75) and np.isclose(row["policy_alone_spl_mean"], 0.7)


def test_a_reference_controller_gets_its_own_row_and_the_ratio_to_the_prior_is_the_means_ratio(tmp_path):
    from bcf_trl.reports.compare import find_runs, summarise, write_comparison

    for seed, spl in enumerate((0.6, 1.0)):
        _fake_run(tmp_path / "bcf" / f"seed{seed}", "apf", seed, {"success_rate": 1.0, "spl": spl}, {"success_rate": 1.0, "spl": 0.4})
    reference = {"env": "nav", "modes": {"prior": {"success_rate": 0.9, "spl": 0.5}}}
    rows = {row["algo"]: row for row in summarise(find_runs(tmp_path), {"planner": reference})}
    assert np.isclose(rows["bcf"]["spl_relative_to_prior"], 0.8 / 0.4)
    assert rows["planner"]["mode"] == "reference" and rows["planner"]["spl_mean"] == 0.5 and rows["planner"]["success_mean"] == 0.9
    with pytest.raises(ValueError, match="one mode"):
        summarise(find_runs(tmp_path), {"two": {"env": "nav", "modes": {"a": {}, "b": {}}}})
    # Through the files: a reference of another task is left out of this task's table.
    (tmp_path / "ref_nav.json").write_text(json.dumps(reference))
    (tmp_path / "ref_panda.json").write_text(json.dumps({**reference, "env": "panda"}))
    written = write_comparison(tmp_path, tmp_path / "out", {"planner": tmp_path / "ref_nav.json", "arm": tmp_path / "ref_panda.json"})
    table = json.loads(written["nav"]["json"].read_text())
    assert [row["algo"] for row in table] == ["bcf", "prior", "planner"]


def test_ship_copies_the_ranked_seeds_deploy_file_and_says_why(tmp_path):
    """recipes/ship.py on fake reacher runs: seed 1 reaches more often (0.9 against 0.5), so its file is shipped.

    A second folder of the same algorithm (``bcf_long``, a better run) is a candidate only under its own name."""
    import yaml

    for label, seed, (success, manipulability) in [("bcf", 0, (0.5, 0.09)), ("bcf", 1, (0.9, 0.07)), ("bcf_long", 0, (1.0, 0.08))]:
        folder = tmp_path / label / f"seed{seed}"
        folder.mkdir(parents=True)
        (folder / "config.yaml").write_text(yaml.safe_dump({"algo": {"name": "bcf"}, "prior": {"name": "rrmc"}, "seed": seed, "env": {"name": "panda"}}))
        (folder / "metrics.csv").write_text("frames,eval/bcf/success_rate\n1000,%s\n" % success)
        final = {"success_rate": success, "manipulability_mean": manipulability}
        (folder / "eval.json").write_text(json.dumps({"frames": 1000, "modes": {"bcf": final, "prior": final}}))
        (folder / "policy.pt").write_bytes(f"weights of {label} seed {seed}".encode())
    proc = subprocess.run([sys.executable, str(REPO / "recipes" / "ship.py"), "--runs", str(tmp_path), "--algos", "bcf", "bcf_long"],
                          capture_output=True, text=True, cwd=REPO, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (tmp_path / "bcf" / "policy.pt").read_bytes() == b"weights of bcf seed 1"
    assert (tmp_path / "bcf_long" / "policy.pt").read_bytes() == b"weights of bcf_long seed 0"
    # Moved, not copied (results/ is in git): one copy, its sha256 in the record.
    assert not (tmp_path / "bcf" / "seed1" / "policy.pt").exists() and (tmp_path / "bcf" / "seed0" / "policy.pt").is_file()
    shipped = json.loads((tmp_path / "bcf" / "shipped.json").read_text())
    assert shipped["seed"] == 1 and shipped["criterion"].startswith("final training-time evaluation: success_rate, then manipulability_mean")
    assert shipped["sha256"] == hashlib.sha256(b"weights of bcf seed 1").hexdigest()
    assert shipped["candidates"] == {"0": {"success_rate": 0.5, "manipulability_mean": 0.09}, "1": {"success_rate": 0.9, "manipulability_mean": 0.07}}

    # Seed 0 trained on and now reaches more often: shipping again puts seed 1's file back and ships seed 0's.
    for name in ("eval.json", "metrics.csv"):
        text = (tmp_path / "bcf" / "seed0" / name).read_text()
        (tmp_path / "bcf" / "seed0" / name).write_text(text.replace("0.5", "0.95"))
    for _ in range(2):  # the second time changes nothing
        proc = subprocess.run([sys.executable, str(REPO / "recipes" / "ship.py"), "--runs", str(tmp_path), "--algos", "bcf"],
                              capture_output=True, text=True, cwd=REPO, timeout=120)
        assert proc.returncode == 0, proc.stderr[-2000:]
        assert (tmp_path / "bcf" / "policy.pt").read_bytes() == b"weights of bcf seed 0"
        assert (tmp_path / "bcf" / "seed1" / "policy.pt").read_bytes() == b"weights of bcf seed 1"
        assert not (tmp_path / "bcf" / "seed0" / "policy.pt").exists()
        assert json.loads((tmp_path / "bcf" / "shipped.json").read_text())["seed"] == 0


def fake_reacher_run(folder, seed: int, success: float, manipulability: float, weights: bytes) -> None:
    """A finished reacher run as ship.py reads it: config, metrics, final evaluation and a deploy file."""
    folder.mkdir(parents=True)
    (folder / "config.yaml").write_text(yaml.safe_dump({"algo": {"name": "bcf"}, "prior": {"name": "rrmc"}, "seed": seed, "env": {"name": "panda"}}))
    (folder / "metrics.csv").write_text("frames,eval/bcf/success_rate\n1000,%s\n" % success)
    final = {"success_rate": success, "manipulability_mean": manipulability}
    (folder / "eval.json").write_text(json.dumps({"frames": 1000, "modes": {"bcf": final, "prior": final}}))
    (folder / "policy.pt").write_bytes(weights)


def ship(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(REPO / "recipes" / "ship.py"), *args], capture_output=True, text=True, cwd=REPO, timeout=120)


def test_ship_to_another_folder_puts_that_folders_file_home_and_records_both_ends(tmp_path):
    """A study's best run shipped as the path users load (``--to``), over a campaign that had shipped its own seed."""
    from bcf_trl.core.shipped import resolve_deploy_file

    campaign, study = tmp_path / "campaign" / "bcf", tmp_path / "study" / "bcf"
    for seed in (0, 1):
        fake_reacher_run(campaign / f"seed{seed}", seed, 0.5 + 0.4 * seed, 0.07, f"campaign seed {seed}".encode())
        fake_reacher_run(study / f"seed{seed}", seed, 1.0, 0.08 + 0.01 * (1 - seed), f"study seed {seed}".encode())
    assert ship("--runs", str(tmp_path / "campaign"), "--algos", "bcf").returncode == 0
    assert (campaign / "policy.pt").read_bytes() == b"campaign seed 1"

    for _ in range(2):  # the second time changes nothing
        proc = ship("--runs", str(tmp_path / "study"), "--algos", "bcf", "--to", str(campaign))
        assert proc.returncode == 0, proc.stderr[-2000:]
        # The campaign's seed 1 is home again; the study's seed 0 (more manipulability, same success) is shipped.
        assert (campaign / "seed1" / "policy.pt").read_bytes() == b"campaign seed 1"
        assert (campaign / "policy.pt").read_bytes() == b"study seed 0"
        assert not (study / "seed0" / "policy.pt").exists() and not (study / "policy.pt").exists()
        assert resolve_deploy_file(study / "seed0" / "policy.pt") == campaign / "policy.pt"
        assert resolve_deploy_file(campaign / "seed1" / "policy.pt") == campaign / "seed1" / "policy.pt"
        arrived = json.loads((campaign / "shipped.json").read_text())
        assert (campaign / arrived["shipped_from"]).resolve() == (study / "seed0" / "policy.pt").resolve()
        assert arrived["sha256"] == hashlib.sha256(b"study seed 0").hexdigest() and arrived["seed_shipped"] == 0
        left = json.loads((study / "shipped.json").read_text())
        assert left["seed"] == 0 and (study / left["shipped_to"]).resolve() == (campaign / "policy.pt").resolve()

    # Shipped in its own folder again: the file comes back from the campaign, whose record of it goes.
    assert ship("--runs", str(tmp_path / "study"), "--algos", "bcf").returncode == 0
    assert (study / "policy.pt").read_bytes() == b"study seed 0" and not (campaign / "policy.pt").exists()
    assert not (campaign / "shipped.json").exists()


def test_ship_to_takes_one_algorithm_and_not_its_own_folder(tmp_path):
    proc = ship("--runs", str(tmp_path), "--algos", "bcf", "sac", "--to", str(tmp_path / "out"))
    assert proc.returncode != 0 and "--to: ships one algorithm's file, got 2 algorithms" in proc.stderr
    proc = ship("--runs", str(tmp_path), "--algos", "bcf", "--to", str(tmp_path / "bcf"))
    assert proc.returncode != 0 and "is the algorithm's own runs folder" in proc.stderr
