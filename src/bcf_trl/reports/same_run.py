"""Whether two run folders hold the same training run, bit for bit.

Two runs of one command are the same run when their final evaluation, their
logged metrics and their checkpoint's tensors are equal. Wall-clock columns
(``time/...``) are left out, since they are never equal. A metric or evaluation
field that only one side reports (added to the logger later) is listed, not
counted as a difference, and neither is a field one side reports as ``None``
(not measured then) where the other has a value. This is how a change is shown
not to alter training (the same short run at two commits, one host), and how a
host is shown to change it (the same commit on two hosts).
"""

from __future__ import annotations

import csv
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase

from bcf_trl.core.checkpoint import read_file
from bcf_trl.core.exceptions import ConfigError
from bcf_trl.reports.same_cells import fields_differ

__all__ = ["compare_runs"]


def _tensors(node: Any, path: str = "") -> dict[str, torch.Tensor]:
    if isinstance(node, torch.Tensor):
        return {path: node}
    found: dict[str, torch.Tensor] = {}
    if isinstance(node, TensorDictBase):  # the replay buffer's rows
        node = {".".join(k) if isinstance(k, tuple) else k: v for k, v in node.items(include_nested=True, leaves_only=True)}
    if isinstance(node, Mapping):
        for key, value in node.items():
            found.update(_tensors(value, f"{path}/{key}"))
    elif isinstance(node, (list, tuple)):
        for index, value in enumerate(node):
            found.update(_tensors(value, f"{path}[{index}]"))
    return found


def _metrics(folder: Path) -> list[dict[str, str]]:
    with open(folder / "metrics.csv", newline="") as handle:
        return [{k: v for k, v in row.items() if not k.startswith("time/")} for row in csv.DictReader(handle)]


def compare_runs(run_a: str | Path, run_b: str | Path) -> dict[str, Any]:
    """Compares two run folders (``eval.json``, ``metrics.csv``, ``checkpoint.pt``).

    Returns:
        ``same`` (True when nothing compared differs), and for each of ``eval``, ``metrics`` and ``checkpoint``
        what was compared and what differs: the evaluation fields per mode, the metrics rows and columns, the
        tensors by their path in the checkpoint (one side's extra tensors count as differences).

    Raises:
        ConfigError: a folder lacks one of the three files.
    """
    a, b = Path(run_a), Path(run_b)
    for folder in (a, b):
        missing = [name for name in ("eval.json", "metrics.csv", "checkpoint.pt") if not (folder / name).is_file()]
        if missing:
            raise ConfigError(f"{folder}: not a finished run folder, it has no {', '.join(missing)}")

    modes_a, modes_b = (json.loads((f / "eval.json").read_text())["modes"] for f in (a, b))
    eval_differ, eval_one_sided = [], []
    for mode in sorted(set(modes_a) | set(modes_b)):
        if mode not in modes_a or mode not in modes_b:
            eval_differ.append(f"{mode} (only one run evaluates it)")
            continue
        differ, one_sided = fields_differ(modes_a[mode], modes_b[mode], f"{mode}/")
        eval_differ += differ
        eval_one_sided += one_sided

    rows_a, rows_b = _metrics(a), _metrics(b)
    metric_differ, metric_one_sided = [], set()
    if len(rows_a) != len(rows_b):
        metric_differ.append(f"rows: {len(rows_a)} against {len(rows_b)}")
    for row_a, row_b in zip(rows_a, rows_b):
        differ, one_sided = fields_differ(row_a, row_b, "")
        metric_differ += [f"frames {row_a.get('frames')}: {name}" for name in differ]
        metric_one_sided.update(one_sided)

    tensors_a, tensors_b = (_tensors(read_file(f / "checkpoint.pt")) for f in (a, b))
    tensor_differ = sorted(
        path
        for path in set(tensors_a) | set(tensors_b)
        if path not in tensors_a
        or path not in tensors_b
        or tensors_a[path].dtype != tensors_b[path].dtype
        or tensors_a[path].shape != tensors_b[path].shape
        or not torch.equal(tensors_a[path], tensors_b[path])
    )
    return {
        "runs": [str(a), str(b)],
        "same": not (eval_differ or metric_differ or tensor_differ),
        "eval": {"modes": sorted(modes_a), "differ": eval_differ, "one_sided": eval_one_sided},
        "metrics": {"rows": [len(rows_a), len(rows_b)], "differ": metric_differ, "one_sided": sorted(metric_one_sided)},
        "checkpoint": {"tensors": [len(tensors_a), len(tensors_b)], "differ": tensor_differ},
    }
