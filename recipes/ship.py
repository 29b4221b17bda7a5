"""Pick the seed to ship per algorithm, by the training-time evaluation, and copy its deploy file.

    python recipes/ship.py --runs results/nav --algos bcf sac residual kl corerl mcf ibrl

For each algorithm, the run folders ``RUNS/<algo>/seed<k>/`` (with ``eval.json`` and
``policy.pt`` from ``recipes/export.py``) are ranked by their final training-time
evaluation of the deployed mode (``bcf_trl.reports.compare.shipped_run``: nav SPL then success,
panda success then manipulability, then the lower seed); the winner's ``policy.pt`` is moved up to
``RUNS/<algo>/policy.pt`` (the path a user loads) and the choice, with the file's sha256, written to
``RUNS/<algo>/shipped.json``. One copy of each file is kept, since results/ is in git: the seed's own
path ``RUNS/<algo>/seed<k>/policy.pt`` still reads it (``bcf_trl.core.shipped.resolve_deploy_file``),
and a seed shipped before goes back to its folder first, so that shipping again after new runs
finished ranks every seed alike. The deployment tables play no part in the choice. The last line
of stdout is JSON.

``--to DIR`` (one algorithm) moves the winner to ``DIR/policy.pt`` instead: the best run of a
study shipped as the path users load, e.g.

    python recipes/ship.py --runs results/panda/confidence/default_110k --algos bcf --to results/panda/bcf

``RUNS/<algo>/shipped.json`` then records where the file went (``shipped_to``) and
``DIR/shipped.json`` where it came from (``shipped_from``); a file shipped to ``DIR`` before, from
its own seed folders or from another study, goes back to its seed folder first.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from cli import fail


def unship(algo_dir: Path) -> None:
    """Moves a file shipped before back to the seed folder its shipped.json says it came from."""
    from bcf_trl.core.shipped import (
        DEPLOY_NAME,
        SHIPPED_FROM,
        SHIPPED_RECORD,
        SHIPPED_TO,
        file_sha256,
        shipped_file,
        shipped_record,
    )

    record = shipped_record(algo_dir)
    if record is not None and SHIPPED_FROM in record:
        # This folder holds another study's shipped file: that study's folder puts it back.
        unship((algo_dir / record[SHIPPED_FROM]).parent.parent)
        return
    shipped = None if record is None else shipped_file(algo_dir, record)
    if record is None or "sha256" not in record or not shipped.is_file():
        return  # nothing was moved here (no file yet, or a copy of an older ship.py that the seed folder still has)
    home = algo_dir / f"seed{int(record['seed'])}" / DEPLOY_NAME
    if home.exists() or file_sha256(shipped) != record["sha256"]:
        fail(f"{algo_dir.name}: {str(shipped)!r} is not the file {SHIPPED_RECORD} says came from {str(home)!r}; "
             "put the seed's file back in its folder and remove the shipped one")
    os.replace(shipped, home)
    arrived = shipped_record(shipped.parent) if SHIPPED_TO in record else None
    if arrived is not None and SHIPPED_FROM in arrived:
        (shipped.parent / SHIPPED_RECORD).unlink()  # the folder it went to no longer holds it


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=Path, required=True)
    parser.add_argument("--algos", nargs="+", required=True)
    parser.add_argument("--to", type=Path, default=None, help="ship the one algorithm's file to TO/policy.pt")
    args = parser.parse_args()
    if args.to is not None and len(args.algos) != 1:
        fail(f"--to: ships one algorithm's file, got {len(args.algos)} algorithms ({' '.join(args.algos)})")
    if args.to is not None and args.to.resolve() == (args.runs / args.algos[0]).resolve():
        fail(f"--to: {str(args.to)!r} is the algorithm's own runs folder; leave --to out to ship there")
    from bcf_trl.core.shipped import DEPLOY_NAME, SHIPPED_FROM, SHIPPED_RECORD, SHIPPED_TO, file_sha256
    from bcf_trl.reports.compare import QUALITY, SHIP_RANK, find_runs, shipped_run

    shipped = {}
    for algo in args.algos:
        unship(args.runs / algo)
        if args.to is not None:
            unship(args.to)  # whatever was shipped there before goes home (the folder's own seed, another study's)
            (args.to / SHIPPED_RECORD).unlink(missing_ok=True)
        # By folder, as deploy_table.py and plot_compare.py name them: one algorithm may have several (bcf, bcf_bc0).
        runs = [r for r in find_runs(args.runs) if r["label"] == algo]
        if not runs:
            fail(f"--algos: no finished run of {algo!r} under {str(args.runs / algo)!r}")
        run = shipped_run(runs)
        source = run["dir"] / DEPLOY_NAME
        if not source.is_file():
            fail(f"{algo}: {str(source)!r} is missing; export it first (recipes/export.py)")
        target = (args.to if args.to is not None else args.runs / algo) / DEPLOY_NAME
        target.parent.mkdir(parents=True, exist_ok=True)
        os.replace(source, target)
        final = run["eval"]["modes"][run["deployed"]]
        quality = QUALITY[run["env"]]
        shipped[algo] = {
            "seed": int(run["seed"]),
            "file": f"{DEPLOY_NAME}, moved here from seed{int(run['seed'])}/{DEPLOY_NAME}",
            "sha256": file_sha256(target),
            "mode": run["deployed"],
            "criterion": f"final training-time evaluation: {', then '.join(SHIP_RANK[run['env']])}, then the lower seed",
            quality: final.get(quality),
            "success_rate": final["success_rate"],
            "candidates": {
                int(r["seed"]): {key: r["eval"]["modes"][r["deployed"]].get(key) for key in SHIP_RANK[run["env"]]}
                for r in sorted(runs, key=lambda r: r["seed"])
            },
            "frames": int(run["eval"]["frames"]),
        }
        if args.to is not None:
            # Paths relative to the folder of each record, so that the pair reads from any checkout.
            went_to = os.path.relpath(target, args.runs / algo)
            shipped[algo]["file"], shipped[algo][SHIPPED_TO] = f"moved to {went_to}", went_to
            arrived = {key: value for key, value in shipped[algo].items() if key not in ("seed", "file", SHIPPED_TO)}
            arrived = {SHIPPED_FROM: os.path.relpath(source, args.to), "seed_shipped": int(run["seed"]), **arrived}
            (args.to / SHIPPED_RECORD).write_text(json.dumps(arrived, indent=2) + "\n")
        (args.runs / algo / SHIPPED_RECORD).write_text(json.dumps(shipped[algo], indent=2) + "\n")
    print(json.dumps(shipped))


if __name__ == "__main__":
    main()
