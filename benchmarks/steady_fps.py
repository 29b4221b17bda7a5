"""Steady-state training frames/s of a finished run, read from its metrics.csv.

Frames/s between the first logged row at or after ``--start`` frames and the
last logged row, from the ``frames`` and ``time/elapsed_s`` columns (the
warm-up, the compile of a compiled update and the final evaluation fall outside
it). Works on run folders of any commit that writes those columns.

    python benchmarks/steady_fps.py runs/x/metrics.csv --start 2000

Prints one JSON object as its last line.
"""

from __future__ import annotations

import argparse
import csv
import json
import math


def steady_frames_per_second(path: str, start: int) -> dict[str, float]:
    with open(path, newline="") as f:
        rows = [r for r in csv.DictReader(f) if r.get("time/elapsed_s") not in (None, "", "nan")]
    timed = [(int(float(r["frames"])), float(r["time/elapsed_s"])) for r in rows]
    timed = [(frames, t) for frames, t in timed if math.isfinite(t)]
    first = next((frames, t) for frames, t in timed if frames >= start)
    last = timed[-1]
    return {"from_frames": first[0], "to_frames": last[0], "seconds": last[1] - first[1], "frames_per_s": (last[0] - first[0]) / (last[1] - first[1])}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("metrics", nargs="+", help="metrics.csv files")
    parser.add_argument("--start", type=int, default=2000)
    args = parser.parse_args()
    print(json.dumps({path: steady_frames_per_second(path, args.start) for path in args.metrics}))


if __name__ == "__main__":
    main()
