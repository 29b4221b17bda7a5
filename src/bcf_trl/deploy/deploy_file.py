"""The deploy file of a trained run: what deployment and evaluation read, nothing that only resuming needs.

A training checkpoint carries the critics and their targets, the optimiser's
moments, the replay buffer and the RNG states (about 40 MB for BCF with ten
members). A deployed controller reads far less: the actor (every member of
BCF's ensemble) for every algorithm, and for IBRL also the twin critics,
which choose between the actor's and the prior's action at every step. The
deploy file keeps exactly those tensors, found as the loss's state-dict
entries that share storage with what the built policy reads
(:meth:`bcf_trl.algorithms.agent.Agent.policy_keys`), plus the configuration the agent
is built from, the env's name, the frames and updates trained and the
algorithm's name, under the ``format`` marker of :mod:`bcf_trl.core.checkpoint`.

>>> export("runs/nav/bcf/.../checkpoint.pt", "results/nav/bcf/policy.pt")

The file loads with :func:`bcf_trl.deploy.load` and ``recipes/evaluate.py
checkpoint=``; resuming training from it is an error.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from bcf_trl.algorithms import get_algorithm
from bcf_trl.algorithms.agent import Agent, make_agent
from bcf_trl.config.task_env import make_task_env
from bcf_trl.config.validate import deployed_config, validate_task
from bcf_trl.core.checkpoint import DEPLOY_FORMAT, DEPLOY_VERSION, is_deploy_file, load_agent_weights, load_checkpoint, save_checkpoint
from bcf_trl.core.exceptions import CheckpointError, ConfigError


def deploy_state(checkpoint: str | Path, trusted: bool = False) -> dict[str, Any]:
    """The content of the deploy file of a training checkpoint.

    Args:
        checkpoint: a ``checkpoint.pt`` written by training.
        trusted: unpickle types beyond the allow-list (a trusted legacy checkpoint only;
            :func:`bcf_trl.core.checkpoint.read_file`). The deploy file written from it holds
            tensors and containers only, and loads without ``trusted``.

    Returns:
        ``format``, ``format_version``, ``algo``, ``config``, ``env_name``,
        ``frames``, ``updates``, ``source`` (the checkpoint's path) and
        ``policy`` (the weights the deployed policy reads, by the loss's state-dict key).

    Raises:
        CheckpointError: the file is missing, unreadable, not a training
            checkpoint (a deploy file included), or its weights do not fit its configuration.
    """
    state = load_checkpoint(checkpoint, trusted=trusted)
    if is_deploy_file(state):
        raise CheckpointError(f"checkpoint: {str(checkpoint)!r} is already a deploy file; export reads a training checkpoint.pt")
    # The deploy file fuses as the run deploys (the deployment training resolved), not as it explored.
    cfg = deployed_config(state["config"], state.get("deployment"))
    validate_task(cfg)
    # One world, never stepped: the agent's shapes and the prior's constants come from it.
    agent = make_agent(cfg, make_task_env(cfg, 1))
    load_agent_weights(agent, state, checkpoint, optimiser=False)
    return agent_deploy_state(agent, cfg, int(state["frames"]), int(state.get("updates", 0)), checkpoint)


def agent_deploy_state(agent: Agent, cfg: Mapping[str, Any], frames: int, updates: int, source: str | Path) -> dict[str, Any]:
    """The deploy file's content for an agent in memory (what :func:`deploy_state` reads from a checkpoint).

    Args:
        agent: the agent built from ``cfg``, with the weights to deploy.
        cfg: its run configuration.
        frames: frames it was trained on.
        updates: gradient updates it was trained with.
        source: where the weights come from (a checkpoint or a run folder), kept for the record.
    """
    return {
        "format": DEPLOY_FORMAT,
        "format_version": DEPLOY_VERSION,
        "algo": get_algorithm(cfg["algo"]["name"]).name,
        "config": cfg,
        "env_name": cfg["env"]["name"],
        "frames": int(frames),
        "updates": int(updates),
        "source": str(source),
        "policy": agent.policy_state_dict(),
    }


def write_deploy_file(state: dict[str, Any], out: str | Path) -> Path:
    """Writes a deploy state (:func:`deploy_state`, :func:`agent_deploy_state`) to ``out``, atomically, creating its folder."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    save_checkpoint(out, state)
    return out


def export(checkpoint: str | Path, out: str | Path, trusted: bool = False) -> Path:
    """Writes the deploy file of a training checkpoint (atomically; the folder is created).

    Args:
        checkpoint: a ``checkpoint.pt`` written by training.
        out: the deploy file to write (e.g. ``results/nav/bcf/policy.pt``).
        trusted: see :func:`deploy_state` (converts a trusted legacy checkpoint into a safe file).

    Returns:
        ``out``.

    Raises:
        CheckpointError: see :func:`deploy_state`.
        ConfigError: ``out`` is the checkpoint itself.
    """
    checkpoint, out = Path(checkpoint), Path(out)
    if out.exists() and checkpoint.exists() and out.resolve() == checkpoint.resolve():
        raise ConfigError(f"out: {str(out)!r} is the checkpoint itself; write the deploy file elsewhere (e.g. policy.pt)")
    return write_deploy_file(deploy_state(checkpoint, trusted=trusted), out)


__all__ = ["agent_deploy_state", "deploy_state", "export", "write_deploy_file"]
