"""Learning curves and the summary table from run folders (see recipes/compare.py).

    python recipes/plot_compare.py runs/compare/nav [--out DIR]

Writes, per task found under the folder, ``compare_<env>.png``,
``compare_<env>.md`` and ``compare_<env>.json``; prints the paths as JSON.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from cli import fail


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("root", type=Path)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    from bcf_trl.compare import write_comparison

    try:
        written = write_comparison(args.root, args.out)
    except FileNotFoundError as err:
        fail(str(err))
    print(json.dumps({env: {k: str(v) for k, v in paths.items()} for env, paths in written.items()}))


if __name__ == "__main__":
    main()
