"""Checkpoint files: atomic writes, and loads that check what they load."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from bcf_trl.exceptions import CheckpointError

# Fields that change the shapes or the meaning of the saved networks: a
# checkpoint cannot be resumed or evaluated under different values.
ARCHITECTURE_FIELDS = ("members", "network", "env.name")


def save_checkpoint(path: str | Path, state: Mapping[str, Any]) -> None:
    """Writes ``state`` to ``path`` atomically (a kill mid-write leaves the old file intact)."""
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(dict(state), tmp)
    os.replace(tmp, path)


def _field(cfg: Mapping[str, Any], dotted: str) -> Any:
    node: Any = cfg
    for part in dotted.split("."):
        node = node.get(part) if isinstance(node, Mapping) else None
    return node


def load_checkpoint(
    path: str | Path,
    expect_env: str | None = None,
    expect_config: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Loads a checkpoint and checks it fits the requested run.

    Args:
        path: the checkpoint file.
        expect_env: the env the caller will use; a mismatch is an error.
        expect_config: the caller's configuration; architecture fields must match.

    Raises:
        CheckpointError: missing or unreadable file, or a mismatch, named by field.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint: no such file {str(path)!r}")
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:  # noqa: BLE001 - any unpickling failure means an unusable file
        raise CheckpointError(f"checkpoint: cannot read {str(path)!r} ({type(err).__name__})") from err
    if not isinstance(state, Mapping) or "config" not in state or "agent" not in state:
        raise CheckpointError(f"checkpoint: {str(path)!r} is not a bcf_trl checkpoint")
    if expect_env is not None and state["env_name"] != expect_env:
        raise CheckpointError(f"env.name: the checkpoint was trained on env={state['env_name']}, not env={expect_env}")
    if expect_config is not None:
        for field in ARCHITECTURE_FIELDS:
            saved, wanted = _field(state["config"], field), _field(expect_config, field)
            if saved != wanted:
                raise CheckpointError(f"{field}: the checkpoint has {saved!r}, the configuration asks for {wanted!r}")
    return state
