"""Whether a deployment table evaluated again gives its committed cells; prints JSON.

    python recipes/deploy_table.py ... --out /tmp/again      # the table's own command, into a fresh folder
    python recipes/same_cells.py results/nav/deployment /tmp/again

Compares every ``eval.json`` under the first folder with the one at the same
path under the second, field by field: how many cells are bit for bit, the
largest relative difference of a number, which fields differ, and which fields
or modes only one side reports. Exit status 0 when every cell is the same, 1 when
something differs (the JSON names it), 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from cli import one_line_errors


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("committed", type=Path, help="the folder of the committed cells")
    parser.add_argument("fresh", type=Path, help="the same table evaluated again")
    args = parser.parse_args()
    with one_line_errors():
        from bcf_trl.reports.same_cells import compare_cells

        report = compare_cells(args.committed, args.fresh)
    print(json.dumps(report))
    sys.exit(0 if report["same"] else 1)


if __name__ == "__main__":
    main()
