"""Candidate confidence signals of a BCF ensemble, and how well each separates states.

BCF hands control to the prior where the ensemble is unsure. Which measure of
"unsure" does that best is an empirical question: this module computes, per
state, every candidate from the members' pre-squash Gaussians (and, where the
critics are at hand, from their Q values), and scores a signal by its AUROC
at separating two sets of states (in- against out-of-distribution, or states of
episodes the policy alone fails against those it succeeds in).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import torch

# Gauss-Hermite nodes for E[f(u)], u ~ N(mu, sigma^2): exact for polynomials of degree < 2 * 32,
# and within 1e-6 of a 10^6-sample Monte Carlo for tanh at the stds BCF's members reach (tests).
_nodes, _weights = np.polynomial.hermite_e.hermegauss(32)
# Plain floats, not arrays: torch.compile bakes them into the graph as constants (two module-level arrays of one
# shape become two guarded inputs, and its guard builder compares them, which fails).
_NODES = tuple(float(x) for x in _nodes)
_WEIGHTS = tuple(float(w) / math.sqrt(2.0 * math.pi) for w in _weights)


def tanh_gaussian_moments(loc: torch.Tensor, scale: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean and std of ``tanh(u)``, ``u ~ N(loc, scale^2)``, elementwise, by Gauss-Hermite quadrature.

    Args:
        loc, scale: pre-squash means and standard deviations, same shape.

    Returns:
        ``(mean, std)`` of the executed action, same shape, computed in float64.
    """
    nodes = torch.tensor(_NODES, dtype=torch.float64, device=loc.device)
    weights = torch.tensor(_WEIGHTS, dtype=torch.float64, device=loc.device)
    u = loc.double().unsqueeze(-1) + scale.double().unsqueeze(-1) * nodes
    action = torch.tanh(u)
    mean = (action * weights).sum(-1)
    second = (action.square() * weights).sum(-1)
    return mean, (second - mean.square()).clamp_min(0.0).sqrt()


def _rms(x: torch.Tensor) -> torch.Tensor:
    """Root mean square over the action dimension: one number per state."""
    return x.double().square().mean(-1).sqrt()


def ensemble_signals(ensemble_loc: torch.Tensor, ensemble_scale: torch.Tensor) -> dict[str, torch.Tensor]:
    """Every actor-based candidate signal per state, from the members' pre-squash Gaussians.

    Args:
        ensemble_loc, ensemble_scale: ``[*states, M, act]``.

    Returns:
        ``{name: [*states]}`` (float64), each the root mean square over the action dimensions of:
        ``presquash_mixture_std`` (the moment-matched mixture's std, what BCF fuses today),
        ``presquash_disagreement`` (std of the members' means), ``presquash_own_std`` (the members'
        own std), and the same three of the executed action ``tanh(u)``: ``action_mixture_std``,
        ``action_disagreement`` (std over members of each member's mean action) and ``action_own_std``.
    """
    loc, scale = ensemble_loc.double(), ensemble_scale.double()
    disagreement = loc.std(-2, unbiased=False)
    own = scale.square().mean(-2).sqrt()
    mixture = (own.square() + disagreement.square()).sqrt()
    action_mean, action_std = tanh_gaussian_moments(loc, scale)
    action_disagreement = action_mean.std(-2, unbiased=False)
    action_own = action_std.square().mean(-2).sqrt()
    action_mixture = (action_own.square() + action_disagreement.square()).sqrt()
    return {
        "presquash_mixture_std": _rms(mixture),
        "presquash_disagreement": _rms(disagreement),
        "presquash_own_std": _rms(own),
        "action_mixture_std": _rms(action_mixture),
        "action_disagreement": _rms(action_disagreement),
        "action_own_std": _rms(action_own),
    }


def auroc(negatives: torch.Tensor | np.ndarray, positives: torch.Tensor | np.ndarray) -> float:
    """Area under the ROC curve of a score that should be higher on ``positives``.

    The probability that a random positive scores above a random negative, ties counting
    one half (the Mann-Whitney U statistic over ``len(neg) * len(pos)``).

    Raises:
        ValueError: an empty set or a non-finite score.
    """
    neg = np.asarray(negatives, dtype=np.float64).ravel()
    pos = np.asarray(positives, dtype=np.float64).ravel()
    if neg.size == 0 or pos.size == 0:
        raise ValueError(f"auroc: both sets need states, got {neg.size} negatives and {pos.size} positives")
    if not (np.isfinite(neg).all() and np.isfinite(pos).all()):
        raise ValueError("auroc: scores must be finite")
    scores = np.concatenate([neg, pos])
    order = np.argsort(scores, kind="mergesort")
    ranks = np.empty(scores.size, dtype=np.float64)
    sorted_scores = scores[order]
    # Average ranks over ties (1-based).
    boundaries = np.flatnonzero(np.diff(sorted_scores)) + 1
    starts = np.concatenate([[0], boundaries])
    ends = np.concatenate([boundaries, [scores.size]])
    for start, end in zip(starts, ends):
        ranks[order[start:end]] = 0.5 * (start + 1 + end)
    rank_sum = ranks[neg.size :].sum()
    u = rank_sum - pos.size * (pos.size + 1) / 2.0
    return float(u / (neg.size * pos.size))


def signal_table(
    negatives: Mapping[str, torch.Tensor], positives: Mapping[str, torch.Tensor]
) -> dict[str, dict[str, float]]:
    """Per signal: its AUROC and its mean on each set (the signals both mappings share)."""
    table = {}
    for name in negatives:
        if name in positives:
            neg, pos = negatives[name], positives[name]
            table[name] = {"auroc": auroc(neg, pos), "mean_negative": float(neg.mean()), "mean_positive": float(pos.mean())}
    return table
