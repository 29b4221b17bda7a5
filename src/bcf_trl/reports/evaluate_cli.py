"""The evaluation run behind ``recipes/evaluate.py``: a checkpoint or deploy file, or the prior alone.

A checkpoint is evaluated under the env it was trained in: the evaluation's
``env`` starts from the checkpoint's, and only the ``env.*`` options the caller
names (the command line's overrides) replace its values, as ``deploy.load``'s
``env_options`` do. The options that then differ from training are printed in
one line and recorded in ``eval.json`` (``env_changed``).
"""

from __future__ import annotations

import copy
import json
import warnings
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import torch

from bcf_trl.algorithms import get_algorithm
from bcf_trl.algorithms.agent import make_agent
from bcf_trl.config.task_env import make_task_env
from bcf_trl.config.validate import (
    deployed_config,
    resolve_threads,
    trust_checkpoint,
    validate_evaluation,
    validate_modes,
    validate_task,
    with_deploy_fusion,
    with_deploy_sigma_d,
)
from bcf_trl.core.checkpoint import load_agent_weights, load_checkpoint
from bcf_trl.core.exceptions import ConfigError
from bcf_trl.trainers.evaluation import evaluate_modes, format_table


# Env options that change what an action means: a policy evaluated under other values acts at another scale.
ACTION_SCALE_KEYS = ("velocity_cap",)


def warn_on_action_scale_change(trained_env: Mapping[str, Any], eval_env: Mapping[str, Any]) -> list[str]:
    """Warns (one line each) where the evaluation's env scales actions unlike the training env.

    Args:
        trained_env: the checkpoint's ``env`` configuration.
        eval_env: the evaluation's.

    Returns:
        The keys that differ.
    """
    changed = [k for k in ACTION_SCALE_KEYS if k in eval_env and trained_env.get(k) != eval_env.get(k)]
    for key in changed:
        warnings.warn(
            f"env.{key}: evaluating at {eval_env.get(key)!r}, the checkpoint trained at {trained_env.get(key)!r}; "
            f"its actions mean other joint speeds here (pass env.{key}={trained_env.get(key)} to match)",
            stacklevel=2,
        )
    return changed


def named_env_options(overrides: Iterable[str]) -> list[tuple[str, ...]]:
    """The ``env`` options a list of hydra overrides names, as key paths.

    ``env.laser_noise=0`` names ``("laser_noise",)``, ``'env.goal_region.x=[..]'``
    ``("goal_region", "x")``, ``+env.k=v`` and ``~env.k`` name ``("k",)``; the group
    choice ``env=nav`` names none (it picks the task, which the checkpoint fixes).
    """
    named = []
    for override in overrides:
        key = override.lstrip("+~").partition("=")[0].strip()
        if key.startswith("env.") and len(key) > len("env."):
            named.append(tuple(key[len("env."):].split(".")))
    return named


_MISSING = object()  # an option the evaluation's configuration does not hold (removed with ~env.<key>)


def evaluation_env(trained: Mapping[str, Any], requested: Mapping[str, Any], named: Iterable[tuple[str, ...]]) -> dict[str, Any]:
    """The checkpoint's env options with the ``named`` ones taken from ``requested`` (removed where it lacks them).

    Args:
        trained: the checkpoint's ``env`` configuration.
        requested: the evaluation configuration's ``env`` (defaults plus the command line).
        named: the key paths the caller chose (:func:`named_env_options`).
    """
    env = copy.deepcopy(dict(trained))
    for path in named:
        source: Any = requested
        for part in path:
            source = source.get(part, _MISSING) if isinstance(source, Mapping) else _MISSING
        target = env
        for part in path[:-1]:
            if not isinstance(target.get(part), dict):
                target[part] = {}
            target = target[part]
        if source is _MISSING:
            target.pop(path[-1], None)
        else:
            target[path[-1]] = copy.deepcopy(source)
    return env


def _flat(options: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in options.items():
        if isinstance(value, Mapping) and value:
            flat.update(_flat(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def changed_env_options(trained: Mapping[str, Any], evaluated: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """``{option: {"trained": value, "evaluated": value}}`` for every (dotted) env option that differs."""
    before, after = _flat(trained), _flat(evaluated)
    return {
        key: {"trained": before.get(key), "evaluated": after.get(key)}
        for key in sorted(set(before) | set(after))
        if before.get(key) != after.get(key)
    }


def _eval_config(cfg: Mapping[str, Any], overrides: Sequence[str]) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """The configuration the agent is built from, and the checkpoint state (None for algo=prior)."""
    if not get_algorithm(cfg["algo"]["name"]).trainable:
        validate_task(cfg)
        return dict(cfg), None
    if not cfg.get("checkpoint"):
        raise ConfigError("checkpoint: required unless algo=prior (e.g. checkpoint=runs/.../checkpoint.pt)")
    state = load_checkpoint(cfg["checkpoint"], expect_env=cfg["env"]["name"], trusted=trust_checkpoint(cfg))
    # The agent and the env are the checkpoint's; only the env options the caller names (and a
    # deployment's own sigma_d) change: a default that moved since training must not change the test.
    env = evaluation_env(state["config"]["env"], cfg["env"], named_env_options(overrides))
    warn_on_action_scale_change(state["config"]["env"], env)
    trained = deployed_config(state["config"], state.get("deployment"))  # a checkpoint deploys as its deploy file
    agent_cfg = with_deploy_sigma_d({**trained, "env": env}, cfg.get("deploy_sigma_d"))
    agent_cfg = with_deploy_fusion(
        agent_cfg, cfg.get("deploy_fusion"), cfg.get("deploy_policy_spread"), cfg.get("deploy_share_reduce"),
        cfg.get("deploy_share_gate"),
    )
    validate_task(agent_cfg)
    return agent_cfg, state


def prepare_evaluation(cfg: Mapping[str, Any], overrides: Sequence[str] = ()) -> tuple[dict[str, Any], Any, Any, list[str]]:
    """The agent of an evaluation configuration, on one batched world per episode.

    Args:
        cfg: the evaluation configuration (``recipes/config/evaluate.yaml`` composed with ``overrides``).
        overrides: the hydra overrides ``cfg`` was composed from (the command line): the ``env.*``
            options they name replace the checkpoint's; every other env option is the checkpoint's.

    Returns:
        ``(agent_cfg, env, agent, modes)``: the configuration the agent was built from
        (the checkpoint's, its ``env`` with the named options replaced), the env, the agent with its
        trained weights (none for ``algo=prior``) and the deploy modes to evaluate.
        The env options that differ from training are printed in one line.
    """
    return _prepare(cfg, overrides)[:4]


def _prepare(cfg: Mapping[str, Any], overrides: Sequence[str]) -> tuple[dict[str, Any], Any, Any, list[str], dict[str, Any]]:
    """:func:`prepare_evaluation`'s tuple and the env options changed since training (:func:`changed_env_options`)."""
    validate_evaluation(cfg)
    torch.set_num_threads(resolve_threads(cfg.get("threads", 1)))
    agent_cfg, state = _eval_config(cfg, overrides)
    changed = {} if state is None else changed_env_options(state["config"]["env"], agent_cfg["env"])
    if changed:
        print("evaluate: env options that differ from training: "
              + ", ".join(f"env.{key}={value['evaluated']!r} (trained at {value['trained']!r})" for key, value in changed.items()))
    algorithm = get_algorithm(agent_cfg["algo"]["name"])
    modes = list(cfg.get("modes") or ["prior", *(m for m in algorithm.modes if m != "prior")])
    if state is None and modes != ["prior"]:
        raise ConfigError("modes: algo=prior evaluates only the prior; pass a checkpoint for policy and bcf")
    if state is not None:
        validate_modes(modes, "modes", algorithm.modes, algorithm.name)
    env = make_task_env(agent_cfg, cfg["episodes"])
    agent = make_agent(agent_cfg, env)
    if state is not None:
        load_agent_weights(agent, state, cfg["checkpoint"], optimiser=False)
        agent.tell_frames(int(state["frames"]))  # schedules (MCF's gate) at the checkpoint's frame count
    return agent_cfg, env, agent, modes, changed


def run_evaluation(cfg: Mapping[str, Any], run_dir: str | Path, overrides: Sequence[str] = ()) -> dict[str, Any]:
    """Evaluates the requested deploy modes and writes ``eval.json`` (figures with ``plot``, GIFs with ``video``).

    Args:
        cfg: the evaluation configuration.
        run_dir: where ``eval.json`` (and figures, videos) go.
        overrides: the hydra overrides ``cfg`` was composed from (see :func:`prepare_evaluation`).

    Returns:
        What ``eval.json`` holds; ``env_changed`` lists the env options that differ from the
        checkpoint's (:func:`changed_env_options`; empty for ``algo=prior``).
    """
    agent_cfg, env, agent, modes, changed = _prepare(cfg, overrides)
    episodes, seed = cfg["episodes"], cfg["seed"]
    if cfg.get("video"):
        from bcf_trl.reports.video import check_video_options, require_renderer

        check_video_options(cfg, episodes)
        require_renderer(env)  # fail before the rollouts, not after them
    keep = bool(cfg.get("plot") or cfg.get("video"))
    summaries, rollouts = evaluate_modes(env, agent.policy, modes, seed=seed, keep_rollouts=keep)
    result = {
        "env": agent_cfg["env"]["name"],
        "algo": agent_cfg["algo"]["name"],
        "prior": agent_cfg["prior"]["name"],
        "checkpoint": cfg.get("checkpoint"),
        "episodes": episodes,
        "seed": seed,
        "env_changed": changed,
        "modes": summaries,
    }
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    if cfg.get("plot"):
        from bcf_trl.trainers.deployment_plots import plot_deployment

        result["figures"] = [str(p) for p in plot_deployment(env, agent.policy, rollouts, run_dir)]
    if cfg.get("video"):
        from bcf_trl.reports.video import write_videos

        result["videos"] = [str(p) for p in write_videos(env, rollouts, run_dir, cfg)]
    (run_dir / "eval.json").write_text(json.dumps(result, indent=2))
    print(format_table(summaries))
    return result
