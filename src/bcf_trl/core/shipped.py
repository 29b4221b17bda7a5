"""The shipped deploy file of an algorithm, and the run folder it came from.

``recipes/ship.py`` picks one seed per algorithm and moves that run's
``<algo>/seed<k>/policy.pt`` up to ``<algo>/policy.pt``, the path a user loads,
writing ``<algo>/shipped.json`` with the seed and the file's sha256. One copy
of each binary is kept (results/ is in git); the seed folder keeps its
eval.json and metrics, and every path that names the seed's file
(``seed<k>/policy.pt``: the deployment tables, the studies' commands, the
``checkpoint`` of their eval.json) resolves to the shipped file through
:func:`resolve_deploy_file`. Nothing here imports torch, so that the recipes
check their file arguments before loading it.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from pathlib import Path
from typing import Any

from bcf_trl.core.exceptions import CheckpointError

DEPLOY_NAME = "policy.pt"
SHIPPED_RECORD = "shipped.json"
SHIPPED_TO = "shipped_to"
SHIPPED_FROM = "shipped_from"
_SEED_FOLDER = re.compile(r"seed(\d+)")


def file_sha256(path: str | Path) -> str:
    """The hex sha256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def shipped_record(algo_dir: str | Path) -> dict[str, Any] | None:
    """``<algo_dir>/shipped.json`` as a dict, or None where there is none."""
    record = Path(algo_dir) / SHIPPED_RECORD
    if not record.is_file():
        return None
    try:
        return json.loads(record.read_text())
    except json.JSONDecodeError as err:
        raise CheckpointError(f"checkpoint: {str(record)!r} is not valid JSON ({err.msg})") from err


def shipped_file(algo_dir: str | Path, record: dict[str, Any]) -> Path:
    """Where the seed named by ``algo_dir``'s record went: ``<algo_dir>/policy.pt``, or its ``shipped_to``."""
    return Path(os.path.normpath(Path(algo_dir) / record.get(SHIPPED_TO, DEPLOY_NAME)))


def shipped_source(path: str | Path) -> Path | None:
    """The shipped file that ``<algo>/seed<k>/policy.pt`` moved to, or None where it did not move.

    Raises:
        CheckpointError: the record names this seed but the shipped file is missing or its sha256
            differs from the record's (a file replaced without ``recipes/ship.py``).
    """
    path = Path(path)
    seed = _SEED_FOLDER.fullmatch(path.parent.name)
    if path.name != DEPLOY_NAME or seed is None:
        return None
    algo_dir = path.parent.parent
    record = shipped_record(algo_dir)
    if record is None or record.get("seed") != int(seed.group(1)) or "sha256" not in record:
        return None
    shipped = shipped_file(algo_dir, record)
    if not shipped.is_file():
        raise CheckpointError(f"checkpoint: {str(path)!r} was shipped as {str(shipped)!r}, which is missing")
    if file_sha256(shipped) != record["sha256"]:
        raise CheckpointError(
            f"checkpoint: {str(shipped)!r} is not the file {SHIPPED_RECORD} records for seed {seed.group(1)} "
            "(sha256 differs); ship it again with recipes/ship.py"
        )
    return shipped


def resolve_deploy_file(path: str | Path) -> Path:
    """The file to read for ``path``: itself where it exists, else the shipped copy of a seed's deploy file.

    Args:
        path: a deploy file, a checkpoint, or ``<algo>/seed<k>/policy.pt`` of the shipped seed.

    Returns:
        ``path`` or, for the shipped seed whose file moved, ``<algo>/policy.pt`` or the record's
        ``shipped_to`` (checked against the sha256 in ``<algo>/shipped.json``).
    """
    path = Path(path)
    if path.exists():
        return path
    return shipped_source(path) or path


__all__ = [
    "DEPLOY_NAME",
    "SHIPPED_FROM",
    "SHIPPED_RECORD",
    "SHIPPED_TO",
    "file_sha256",
    "resolve_deploy_file",
    "shipped_file",
    "shipped_record",
    "shipped_source",
]
