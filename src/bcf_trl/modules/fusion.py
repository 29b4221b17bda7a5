"""Gaussian fusion: the product of experts and the moments of an ensemble.

Both functions take standard deviations (not variances), stack the experts or
members along ``dim`` and broadcast over every other dimension. The prior's
Gaussian arrives already in the fusion space (:mod:`bcf_trl.priors.space`).
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from bcf_trl.core.exceptions import ConfigError
from bcf_trl.modules.confidence import tanh_gaussian_moments

# How BCF turns the two Gaussians into the executed action (see blend_actions and BCFPolicy):
#   product: tanh of the product of the two pre-squash Gaussians (the paper's rule);
#   blend:   the product's precision share s weighs the two experts' actions, a = s * prior + (1 - s) * tanh(policy),
#            so a confidently wrong policy mean, unbounded before the tanh, pulls by at most (1 - s) in action units.
FUSION_RULES = ("product", "blend")
# Which spread of the ensemble is the policy's std in the product (see BCFPolicy):
#   mixture: the moment-matched mixture's std, the members' own std and their disagreement together (the paper's);
#   disagreement: the std of the members' means alone (the members' own std measures their exploration, and a
#                 member whose mean sits deep in tanh's saturation executes the same action whatever that std).
#   action_disagreement: the std over members of each member's mean executed action E[tanh(u_m)], against the
#                 prior's std in action units (the share is computed in action units).
#   action_mixture: the ensemble's predictive std of the executed action, by the law of total variance over
#                 members: Var[a] = mean_m Var[tanh(u_m)] + Var_m E[tanh(u_m)], against the prior's std in
#                 action units. An untrained member explores (its own action std is large: the prior leads),
#                 a saturated one executes the same action whatever its pre-squash std (it is sure).
POLICY_SPREADS = ("mixture", "disagreement", "action_disagreement", "action_mixture")
# The spreads whose share is computed in action units (against the prior's action-space std).
ACTION_SPREADS = ("action_disagreement", "action_mixture")
# Whether each action dimension keeps its own prior share (none) or one share rules the whole action: the
# largest dimension's (max), their average (mean), or the share of the two experts' total variances, summed over
# the dimensions (pooled): the product of the two isotropic Gaussians with each expert's average variance, so
# a dimension counts by how unsure the policy is there, not by how far its own share has saturated; or the same
# sums weighted by how far each dimension moves the task (task): on a reacher w_j = ||J_p[:, j]||^2 (times the joint's
# velocity scale squared), so the shares are those of the two experts' end-effector velocity variances,
# tr(J Sigma J^T), and a joint that barely moves the flange (the wrist's roll) cannot hand the arm to the prior.
SHARE_REDUCTIONS = ("none", "max", "mean", "pooled", "task")
# share_gate: instead of the product's sigma^2 / (sigma^2 + sigma_d^2), a piecewise-linear gate on the policy's
# action-units spread: the policy acts alone below `low`, the prior alone above `high` (CHEQ's map, Cramer et al.
# 2024, on the actor's spread); `low` and `high` are read off the spread's quantiles on the training
# distribution (recipes/calibrate_gate.py), so that "unsure" means "less sure than the policy was where it learned".
# The smallest disagreement the product reads: members that agree exactly still leave the prior a share.
MIN_DISAGREEMENT = 1e-3


def _check_pair(locs: torch.Tensor, scales: torch.Tensor) -> None:
    if locs.shape != scales.shape:
        raise ValueError(f"locs and scales must have the same shape, got {tuple(locs.shape)} and {tuple(scales.shape)}")
    if not bool((scales > 0).all()):
        raise ValueError("scales must be strictly positive (standard deviations)")


def _normalised_dim(dim: int, ndim: int) -> int:
    if not -ndim <= dim < ndim:
        raise ValueError(f"dim={dim} is out of range for tensors with {ndim} dimensions")
    return dim % ndim


def fuse_gaussians(
    locs: torch.Tensor,
    scales: torch.Tensor,
    weights: torch.Tensor | None = None,
    dim: int = 0,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Normalised (weighted) product of K independent Gaussians.

    With precisions ``w_k / sigma_k^2``: ``sigma^2 = 1 / sum_k w_k / sigma_k^2`` and
    ``mu = sigma^2 * sum_k w_k mu_k / sigma_k^2``.

    Args:
        locs: expert means stacked along ``dim``.
        scales: expert standard deviations, same shape as ``locs``, all > 0.
        weights: optional non-negative precision weights: a 1-D tensor of
            length K weighs the K experts along ``dim`` (MCF's gate:
            ``(alpha, 1 - alpha)``, whatever the other dimensions); any other
            shape must broadcast to ``locs``. ``None`` means 1 each. Along
            ``dim`` at least one weight must be positive.
        dim: the expert dimension.

    Returns:
        ``(loc, scale)`` of the fused Gaussian, with ``dim`` reduced.
    """
    _check_pair(locs, scales)
    dim = _normalised_dim(dim, locs.ndim)
    # Precisions relative to the most certain expert: the ratios lie in (0, 1],
    # so nothing overflows for scales anywhere in [1e-6, 1e6] in float32.
    log_scales = scales.log()
    min_log_scale = log_scales.amin(dim=dim, keepdim=True)
    relative_precision = torch.exp(-2.0 * (log_scales - min_log_scale))
    if weights is not None:
        weights = torch.as_tensor(weights, dtype=locs.dtype, device=locs.device)
        if weights.ndim == 1 and locs.ndim > 1:
            # One weight per expert: lay it along the expert dimension. Left to
            # plain broadcasting it would line up with the last (action)
            # dimension and gate actions instead of experts whenever K == act.
            if weights.shape[0] != locs.shape[dim]:
                raise ValueError(f"weights of length {weights.shape[0]} do not match the {locs.shape[dim]} experts along dim={dim}")
            weights = weights.reshape([-1 if d == dim else 1 for d in range(locs.ndim)])
        try:
            weights = torch.broadcast_to(weights, locs.shape)
        except RuntimeError as err:
            raise ValueError(f"weights of shape {tuple(weights.shape)} do not broadcast to {tuple(locs.shape)}") from err
        if bool((weights < 0).any()) or not bool(torch.isfinite(weights).all()):
            raise ValueError("weights must be finite and non-negative")
        if not bool((weights.sum(dim=dim) > 0).all()):
            raise ValueError("weights must have a positive entry along the expert dimension")
        relative_precision = relative_precision * weights
    total = relative_precision.sum(dim=dim, keepdim=True)
    share = relative_precision / total
    loc = (share * locs).sum(dim=dim)
    scale = (torch.exp(min_log_scale) / total.sqrt()).squeeze(dim)
    return loc, scale


def fuse_pair(
    loc_a: torch.Tensor, scale_a: torch.Tensor, loc_b: torch.Tensor, scale_b: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The product of two Gaussians, unchecked: the policy's per-step fast path.

    Same result as :func:`fuse_gaussians` on the stacked pair (for scales in
    [1e-6, 1e6] the precisions stay within float32), without its input
    checks or stacking; the caller guarantees positive, finite scales.

    Returns:
        ``(loc, scale, share_b)``, with ``share_b`` the second expert's fraction
        of the fused precision.
    """
    precision_a = scale_a.pow(-2)  # one kernel, bit-identical to 1 / scale^2
    precision_b = scale_b.pow(-2)
    variance = (precision_a + precision_b).reciprocal_()
    share_b = precision_b * variance
    loc = loc_a + share_b * (loc_b - loc_a)
    return loc, variance.sqrt(), share_b


def blend_actions(policy_action: torch.Tensor, prior_action: torch.Tensor, prior_share: torch.Tensor) -> torch.Tensor:
    """``prior_share * prior_action + (1 - prior_share) * policy_action``, in action units.

    Where ``prior_share`` is exactly 1 (or 0) the other expert is not read at
    all, so a non-finite value there (a broken ensemble, an invalid prior)
    never reaches the action.
    """
    prior_part = torch.where(prior_share > 0, prior_share * prior_action, torch.zeros_like(prior_share))
    policy_part = torch.where(prior_share < 1, (1 - prior_share) * policy_action, torch.zeros_like(prior_share))
    return prior_part + policy_part


def check_share_gate(gate: object, field: str = "share_gate") -> tuple[float, float] | None:
    """``gate`` as ``(low, high)`` with ``0 <= low < high``, finite (None: no gate); anything else is a
    ConfigError naming ``field``."""
    if gate is None:
        return None
    try:
        low, high = (float(v) for v in gate)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise ConfigError(f"{field}: expected [low, high] (action units), got {gate!r}") from None
    if not (math.isfinite(low) and math.isfinite(high) and 0.0 <= low < high):
        raise ConfigError(f"{field}: expected finite 0 <= low < high, got [{low}, {high}]")
    return low, high


def action_variance(ensemble_loc: torch.Tensor, ensemble_scale: torch.Tensor, spread: str) -> torch.Tensor:
    """The policy's variance in action units per action dimension, as BCF's product and gate read it (float64).

    Args:
        ensemble_loc, ensemble_scale: the members' pre-squash Gaussians, ``[..., M, A]``.
        spread: ``action_disagreement`` (the variance over members of each member's mean executed action,
            floored at ``MIN_DISAGREEMENT**2``) or ``action_mixture`` (that plus the members' own action
            variance averaged: the law of total variance over members).

    Returns:
        ``[..., A]``.
    """
    if spread not in ACTION_SPREADS:
        raise ConfigError(f"spread: expected a spread in action units, one of {ACTION_SPREADS}; got {spread!r}")
    member_actions, member_stds = tanh_gaussian_moments(ensemble_loc, ensemble_scale)
    variance = member_actions.std(-2, unbiased=False).clamp_min(MIN_DISAGREEMENT).square()
    if spread == "action_mixture":
        variance = variance + member_stds.square().mean(-2)
    return variance


def reduce_share(
    share: torch.Tensor,
    policy_var: torch.Tensor,
    prior_var: torch.Tensor,
    reduce: str,
    task_weight: torch.Tensor | None = None,
) -> torch.Tensor:
    """One prior share for the whole action (last dimension), broadcast back to ``share``'s shape.

    Args:
        share: ``[..., d]`` the per-dimension shares ``policy_var / (policy_var + prior_var)``.
        policy_var, prior_var: ``[..., d]`` the two experts' variances the shares were read from.
        reduce: ``max`` or ``mean`` of ``share``; ``pooled``: ``sum(policy_var) / sum(policy_var + prior_var)``;
            ``task``: the same sums weighted by ``task_weight``.
        task_weight: ``[..., d]`` non-negative weights, how far each dimension moves the task (``task`` only).
    """
    if reduce == "max":
        whole = share.amax(-1, keepdim=True)
    elif reduce == "mean":
        whole = share.mean(-1, keepdim=True)
    elif reduce == "pooled":
        whole = policy_var.sum(-1, keepdim=True) / (policy_var + prior_var).sum(-1, keepdim=True)
    elif reduce == "task":
        if task_weight is None:
            raise ValueError("reduce: 'task' needs task_weight")
        weight = task_weight.to(policy_var.dtype)
        total = (weight * (policy_var + prior_var)).sum(-1, keepdim=True)
        # A configuration where no joint moves the task (a singular arm) leaves the share to the plain sums.
        pooled = policy_var.sum(-1, keepdim=True) / (policy_var + prior_var).sum(-1, keepdim=True)
        whole = torch.where(total > 0, (weight * policy_var).sum(-1, keepdim=True) / total.clamp_min(1e-30), pooled)
    else:
        raise ValueError(f"reduce: expected one of {SHARE_REDUCTIONS[1:]}, got {reduce!r}")
    return whole.expand_as(share)


def gate_share(spread: torch.Tensor, low: float, high: float) -> torch.Tensor:
    """The prior's share from the policy's spread by a piecewise-linear gate: 0 at or below ``low``,
    1 at or above ``high``, linear between (``0 <= low < high``)."""
    return ((spread - low) / (high - low)).clamp(0.0, 1.0)


def mixture_moments(locs: torch.Tensor, scales: torch.Tensor, dim: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean and standard deviation of the uniform mixture of Gaussians.

    ``mu = mean_m mu_m``; ``sigma^2 = mean_m sigma_m^2 + mean_m (mu_m - mu)^2``: the
    spread term is computed from deviations, which stays accurate in float32
    when ``|mu| >> sigma`` (the ``E[sigma^2 + mu^2] - mu^2`` form cancels).

    Args:
        locs: member means stacked along ``dim``.
        scales: member standard deviations, same shape, all > 0.
        dim: the member dimension.

    Returns:
        ``(loc, scale)`` of the moment-matched Gaussian, with ``dim`` reduced.
    """
    _check_pair(locs, scales)
    return mixture_moments_unchecked(locs, scales, _normalised_dim(dim, locs.ndim))


def mixture_moments_unchecked(locs: torch.Tensor, scales: torch.Tensor, dim: int) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`mixture_moments` without its input checks (host syncs): the per-step fast path.

    The caller guarantees matching shapes, positive scales and a valid ``dim``.
    """
    loc = locs.mean(dim)
    spread = (locs - loc.unsqueeze(dim)).square_().mean(dim)
    return loc, scales.square().mean(dim).add_(spread).sqrt_()


class FusionModule(TensorDictModuleBase):
    """Fuses the policy and prior Gaussians into ``loc``/``scale``.

    Reads ``policy_loc``, ``policy_scale`` (pre-squash) and
    ``prior_presquash_loc``, ``prior_presquash_scale`` (the prior's Gaussian in
    the fusion space, from :class:`bcf_trl.priors.ControlPrior`); writes
    ``loc``, ``scale`` (pre-squash) and ``prior_share``, the prior's fraction
    of the fused precision per action dimension (1: the prior decides, 0: the
    policy does).
    """

    def __init__(self) -> None:
        super().__init__()
        self.in_keys = ["policy_loc", "policy_scale", "prior_presquash_loc", "prior_presquash_scale"]
        self.out_keys = ["loc", "scale", "prior_share"]

    def fuse(
        self, policy_loc: torch.Tensor, policy_scale: torch.Tensor, prior_loc: torch.Tensor, prior_scale: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(loc, scale, prior_share)`` on tensors, both Gaussians in the pre-squash space."""
        # Both scales come from modules that keep them positive (softplus + floor, sigma_d floor).
        return fuse_pair(policy_loc, policy_scale, prior_loc, prior_scale)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        loc, scale, prior_share = self.fuse(*(tensordict.get(key) for key in self.in_keys))
        tensordict.set("loc", loc)
        tensordict.set("scale", scale)
        tensordict.set("prior_share", prior_share)
        return tensordict
