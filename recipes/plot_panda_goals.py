"""The reacher's manipulability-and-uncertainty figure from a shipped BCF file (bcf_trl.reports.panda_goal_figure).

    python recipes/plot_panda_goals.py --checkpoint results/panda/bcf/seed1/policy.pt \
        --sets train behind --seed 0 --out docs/figures/panda_manipulability_uncertainty.png

Writes the PNG and, beside it, a .json with each goal's numbers (per mode:
mean manipulability, reached at the end, failed; the BCF policy's mean std and
prior share); the last line of stdout is that JSON.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from cli import add_evaluate_overrides, deploy_file_exists, fail, one_line_errors

CONFIG_DIR = Path(__file__).resolve().parent / "config"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", type=Path, required=True, help="a BCF deploy file or checkpoint of env=panda")
    parser.add_argument("--sets", nargs="+", default=["train", "behind"], help="condition sets, one row each")
    parser.add_argument("--seed", type=int, default=0, help="seed of the evaluation episode (episode 0 of each set)")
    add_evaluate_overrides(parser, "env.velocity_cap=null for a file trained at that scale")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    if not deploy_file_exists(args.checkpoint):
        fail(f"--checkpoint: no file {str(args.checkpoint)!r}")
    with one_line_errors():
        from bcf_trl.reports.panda_goal_figure import plot_goals

        png, numbers = plot_goals(CONFIG_DIR, args.checkpoint, args.sets, args.seed, args.out, args.overrides)
    result = {"figure": str(png), "checkpoint": str(args.checkpoint), "seed": args.seed, "goals": numbers}
    png.with_suffix(".json").write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
