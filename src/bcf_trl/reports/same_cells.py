"""Whether a deployment table evaluated again gives the cells that were committed.

A deployment table's numbers are its cells, one ``eval.json`` per controller and
condition set (``OUT/<algo>/seed<k>/<set>/eval.json``). Evaluating the table's
command again into a fresh folder and comparing cell by cell shows whether the
committed numbers are what the command computes: bit for bit on the host that
wrote them, and on another host within the rounding of float32 (the largest
relative difference says how far). A field or a mode only one side reports (a
diagnostic the older cells predate, a mode the command leaves out) is listed,
not counted as a difference; a field is "not measured" by the same rule as in
the run comparison (absent or ``None``).
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Mapping
from numbers import Real
from pathlib import Path
from typing import Any

from bcf_trl.core.exceptions import ConfigError

__all__ = ["compare_cells", "fields_differ"]


def fields_differ(a: Mapping[str, Any], b: Mapping[str, Any], prefix: str) -> tuple[list[str], list[str]]:
    """(fields whose values differ, fields only one side measures), both named ``prefix/field``.

    The one rule for what "not measured" means, shared by these deployment-cell comparisons and
    the run comparison (``same_run``).
    """
    differ, one_sided = [], []
    for key in sorted(set(a) | set(b)):
        value_a, value_b = a.get(key), b.get(key)  # absent, None and "" (an empty CSV cell): not measured
        if value_a == value_b:
            continue
        measured_by_both = value_a not in (None, "") and value_b not in (None, "")
        (differ if measured_by_both else one_sided).append(f"{prefix}{key}")
    return differ, one_sided


def _relative_difference(a: Any, b: Any) -> float | None:
    """|a - b| / |a| for two real numbers (|b| where a is 0); None for anything else."""
    if isinstance(a, bool) or isinstance(b, bool) or not isinstance(a, Real) or not isinstance(b, Real):
        return None
    scale = abs(a) if a != 0 else abs(b)
    return abs(a - b) / scale if scale else 0.0


def compare_cells(committed: str | Path, fresh: str | Path) -> dict[str, Any]:
    """Compares every ``eval.json`` under ``committed`` with the one at the same path under ``fresh``.

    Returns:
        ``same`` (every cell found and equal in every field both report), ``cells`` (how many ``committed`` holds),
        ``bit_identical`` (how many of them are equal), ``missing`` (cells ``fresh`` lacks),
        ``largest_relative_difference`` (over the numbers that differ), ``differ`` (each differing field by name,
        with how many cells it differs in) and ``one_sided`` (the modes and fields only one side reports).

    Raises:
        ConfigError: ``committed`` holds no ``eval.json``, or ``fresh`` is not a folder.
    """
    old, new = Path(committed), Path(fresh)
    cells = sorted(path.relative_to(old) for path in old.rglob("eval.json"))
    if not cells:
        raise ConfigError(f"{old}: holds no eval.json to compare")
    if not new.is_dir():
        raise ConfigError(f"{new}: not a folder")

    missing: list[str] = []
    differ: Counter[str] = Counter()
    one_sided: set[str] = set()
    identical = 0
    largest = 0.0
    for cell in cells:
        if not (new / cell).is_file():
            missing.append(str(cell))
            continue
        modes_old, modes_new = (json.loads((root / cell).read_text())["modes"] for root in (old, new))
        equal = True
        for mode in sorted(set(modes_old) | set(modes_new)):
            if mode not in modes_old or mode not in modes_new:
                one_sided.add(f"{mode} (one side evaluates it)")
                continue
            fields_old, fields_new = modes_old[mode], modes_new[mode]
            differing, only_one = fields_differ(fields_old, fields_new, "")
            one_sided.update(f"{mode}/{field}" for field in only_one)
            for field in differing:
                equal = False
                differ[f"{mode}/{field}"] += 1
                relative = _relative_difference(fields_old[field], fields_new[field])
                largest = max(largest, float("inf") if relative is None else relative)
        identical += equal
    return {
        "folders": [str(old), str(new)],
        "same": identical == len(cells),
        "cells": len(cells),
        "bit_identical": identical,
        "missing": missing,
        "largest_relative_difference": largest,
        "differ": dict(sorted(differ.items())),
        "one_sided": sorted(one_sided),
    }
