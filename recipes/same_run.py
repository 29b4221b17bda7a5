"""Whether two run folders hold the same training run, bit for bit; prints JSON.

    python recipes/same_run.py RUN_A RUN_B

Compares the final evaluation (``eval.json``), the logged metrics without their
wall-clock columns (``metrics.csv``) and every tensor of the checkpoint
(weights, optimiser state, replay buffer). Exit status 0 when they are the same
run, 1 when something differs (the JSON names it), 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from cli import one_line_errors


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_a", type=Path)
    parser.add_argument("run_b", type=Path)
    args = parser.parse_args()
    with one_line_errors():
        from bcf_trl.reports.same_run import compare_runs

        report = compare_runs(args.run_a, args.run_b)
    print(json.dumps(report))
    sys.exit(0 if report["same"] else 1)


if __name__ == "__main__":
    main()
