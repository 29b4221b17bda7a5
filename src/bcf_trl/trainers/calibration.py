"""Calibrating BCF's share gate on the training distribution: "unsure" as "less sure than where it learned";
and the deployment a BCF run's configuration asks for (``deployment``: one share, an out-of-distribution floor),
resolved at the end of training (:func:`calibrate_deployment`).

The product's share ``sigma^2 / (sigma^2 + sigma_d^2)`` reads the policy's spread against a fixed floor, and on
both tasks the members' spread where the policy fails is only about twice the spread where it succeeds
(docs/studies/confidence.md): no one floor separates them. The gate
(:func:`bcf_trl.modules.fusion.gate_share`) hands the prior the whole action above a threshold instead, and the
thresholds come from the policy's own spread on states of the training distribution: ``low`` and ``high`` are
two quantiles of it, measured on BCF's deterministic rollouts of calibration episodes (seeds kept apart from
any evaluation's). A state whose spread exceeds the ``high`` quantile of the states the policy was trained on
is one the prior should take.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch
from tensordict import TensorDictBase

from bcf_trl.config.task_env import make_task_env
from bcf_trl.core.exceptions import ConfigError
from bcf_trl.modules.fusion import SHARE_REDUCTIONS, action_variance, check_share_gate
from bcf_trl.modules.novelty import MIN_FEATURE_STD, ObservationNovelty, leave_one_episode_out
from bcf_trl.modules.policy import BCFPolicy
from bcf_trl.trainers.evaluation import rollout_mode


def action_spread(ensemble_loc: torch.Tensor, ensemble_scale: torch.Tensor, spread: str) -> torch.Tensor:
    """The policy's action-units spread per action dimension, as BCF's gate reads it: the square root of
    :func:`bcf_trl.modules.fusion.action_variance` (float64, ``[..., A]``)."""
    return action_variance(ensemble_loc, ensemble_scale, spread).sqrt()


def gate_statistic(spread: torch.Tensor, share_reduce: str) -> torch.Tensor:
    """The values the gate's thresholds are quantiles of: under ``max`` one per state (the largest dimension's
    spread, since the gate is monotone the whole action's share is the gate of it); otherwise every dimension's."""
    if share_reduce not in SHARE_REDUCTIONS:
        raise ConfigError(f"share_reduce: expected one of {SHARE_REDUCTIONS}, got {share_reduce!r}")
    return spread.amax(-1).reshape(-1) if share_reduce == "max" else spread.reshape(-1)


def episode_states(rollout: TensorDictBase) -> torch.Tensor:
    """``[worlds, T]`` bool: the steps of each world's first episode (up to and including its first ``done``)."""
    done = rollout.get(("next", "done")).reshape(-1, rollout.shape[-1])
    steps = done.shape[-1]
    last = torch.where(done.any(-1), done.float().argmax(-1), torch.full_like(done[:, 0], steps - 1, dtype=torch.long))
    return torch.arange(steps)[None, :] <= last[:, None]


def _quantile_pair(quantiles: Sequence[float]) -> tuple[float, float]:
    checked = check_share_gate(quantiles, "quantiles")
    if checked is None or checked[1] > 1.0:
        raise ConfigError(f"quantiles: expected 0 <= q_low < q_high <= 1, got {None if checked is None else list(checked)}")
    return checked


def _thresholds(values: torch.Tensor, q_low: float, q_high: float, whose: str) -> tuple[float, float]:
    """The two quantiles of ``values`` a gate runs between; equal ones would make a step, not a gate."""
    low, high = torch.quantile(values, torch.tensor([q_low, q_high], dtype=values.dtype)).tolist()
    if not high > low:
        raise ConfigError(f"quantiles: the {whose} {q_low} and {q_high} quantiles are equal ({low:.4g}); choose levels further apart")
    return low, high


def calibrate_gate(
    rollout: TensorDictBase, spread: str, share_reduce: str, quantiles: Sequence[float]
) -> dict[str, Any]:
    """The gate's ``[low, high]`` from the policy's spread on the states of ``rollout``.

    Args:
        rollout: BCF's deterministic rollout on calibration episodes of the training distribution (written by
            ``BCFPolicy``: ``ensemble_loc`` and ``ensemble_scale`` per step).
        spread: see :func:`action_spread`.
        share_reduce: see :func:`gate_statistic`.
        quantiles: ``(q_low, q_high)``, ``0 <= q_low < q_high <= 1``.

    Returns:
        ``share_gate`` (``[low, high]``), ``quantiles``, ``states`` (how many were read) and the statistic's
        ``mean`` and ``max``.
    """
    q_low, q_high = _quantile_pair(quantiles)
    loc = rollout.get("ensemble_loc")
    steps = rollout.shape[-1]
    loc = loc.reshape(-1, steps, *loc.shape[-2:])
    scale = rollout.get("ensemble_scale").reshape(loc.shape)
    inside = episode_states(rollout)
    values = gate_statistic(action_spread(loc[inside], scale[inside], spread), share_reduce)
    low, high = _thresholds(values, q_low, q_high, "spread's")
    return {
        "share_gate": [low, high],
        "quantiles": [q_low, q_high],
        "states": int(values.numel()),
        "mean": float(values.mean()),
        "max": float(values.max()),
    }


def calibrate_novelty(rollout: TensorDictBase, quantiles: Sequence[float], observation_key: str = "observation") -> dict[str, Any]:
    """The novelty detector of a calibration rollout (:class:`bcf_trl.modules.novelty.ObservationNovelty`).

    The reference set is every state of each world's first episode; the gate's ``[low, high]`` are the
    ``quantiles`` of the states' leave-one-episode-out distances (each to the nearest state of another episode,
    standardised by the set's mean and std).

    Returns:
        ``novelty`` (the detector's record: ``reference``, ``mean``, ``std``, ``gate``) and ``calibration``
        (``quantiles``, ``states``, the distances' ``mean`` and ``max``).
    """
    q_low, q_high = _quantile_pair(quantiles)
    inside = episode_states(rollout)
    observations = rollout.get(observation_key).reshape(*inside.shape, -1)[inside].float()
    episode = torch.arange(inside.shape[0])[:, None].expand_as(inside)[inside]
    mean, std = observations.mean(0), observations.std(0).clamp_min(MIN_FEATURE_STD)
    distances = leave_one_episode_out(observations, episode, mean, std)
    low, high = _thresholds(distances, q_low, q_high, "distances'")
    detector = ObservationNovelty(observations, [low, high], mean, std)
    return {
        "novelty": detector.record(),
        "calibration": {"quantiles": [q_low, q_high], "states": int(distances.numel()),
                        "mean": float(distances.mean()), "max": float(distances.max())},
    }


def gated_config(cfg: Mapping[str, Any], gate: Sequence[float], spread: str, share_reduce: str) -> dict[str, Any]:
    """``cfg`` deploying BCF as the gated blend: ``fusion=blend``, the spread, the reduction and the gate."""
    checked = check_share_gate(gate)
    if checked is None:
        raise ConfigError("share_gate: gated_config needs [low, high], got None")
    return {**cfg, "fusion": "blend", "policy_spread": spread, "share_reduce": share_reduce, "share_gate": list(checked)}


def ood_gated_config(cfg: Mapping[str, Any], gate: Sequence[float]) -> dict[str, Any]:
    """``cfg`` with the gate as a floor on the share (``ood_gate``), the file's own fusion otherwise."""
    checked = check_share_gate(gate, "ood_gate")
    if checked is None:
        raise ConfigError("ood_gate: ood_gated_config needs [low, high], got None")
    return {**cfg, "ood_gate": list(checked)}


def calibrate_deployment(cfg: Mapping[str, Any], policy: BCFPolicy) -> dict[str, Any] | None:
    """How a trained BCF deploys, from its configuration's ``deployment`` block (None: as it trained).

    ``deployment.fusion`` and ``deployment.share_reduce`` (not null) replace the training's ``fusion`` and
    ``share_reduce``; ``deployment.novelty_gate`` (not null) fits a novelty detector to the observations of the
    same calibration rollouts (:func:`calibrate_novelty`); ``deployment.ood_gate``
    (``[q_low, q_high]``, not null) becomes the policy's ``ood_gate``: the two quantiles of the largest
    dimension's action disagreement on BCF's deterministic rollouts of ``calibration_episodes`` episodes of the
    training distribution, seeded ``calibration_seed`` (as ``recipes/calibrate_gate.py --as-ood-gate`` reads a
    deploy file). Other algorithms deploy as they trained.

    Returns:
        ``fusion``, ``share_reduce``, ``ood_gate`` and ``novelty`` (each None where the block leaves it), and the
        calibrations' records. The calibration rolls BCF out as it trained (the floor is read from the states it learned on).
    """
    request = cfg.get("deployment") or {}
    fusion, reduce, quantiles = request.get("fusion"), request.get("share_reduce"), request.get("ood_gate")
    novelty_quantiles = request.get("novelty_gate")
    if cfg["algo"]["name"] != "bcf" or all(v is None for v in (fusion, reduce, quantiles, novelty_quantiles)):
        return None
    resolved: dict[str, Any] = {"fusion": fusion, "share_reduce": reduce, "ood_gate": None, "novelty": None}
    if quantiles is not None or novelty_quantiles is not None:
        episodes, seed = int(request["calibration_episodes"]), int(request["calibration_seed"])
        env = make_task_env(cfg, episodes)
        try:
            rollout = rollout_mode(env, policy, "bcf", seed).cpu()
        finally:
            env.close()
        if quantiles is not None:
            calibration = calibrate_gate(rollout, "action_disagreement", "max", quantiles)
            resolved["ood_gate"] = calibration.pop("share_gate")
            resolved["calibration"] = {"episodes": episodes, "seed": seed, **calibration}
        if novelty_quantiles is not None:
            fitted = calibrate_novelty(rollout, novelty_quantiles, policy.ensemble_actor.in_keys[0])
            resolved["novelty"] = fitted["novelty"]
            resolved["novelty_calibration"] = {"episodes": episodes, "seed": seed, **fitted["calibration"]}
    return resolved


__all__ = [
    "action_spread",
    "calibrate_deployment",
    "calibrate_gate",
    "calibrate_novelty",
    "episode_states",
    "gate_statistic",
    "gated_config",
    "ood_gated_config",
]
