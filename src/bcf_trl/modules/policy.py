"""The BCF policy: ensemble actor -> mixture -> control prior -> fusion -> squashed action.

It is one ``TensorDictModuleBase``, runnable by any TorchRL collector. Under
``ExplorationType.RANDOM`` it samples ``u ~ N(loc, scale)`` and emits
``tanh(u)``; under any other exploration type it emits ``tanh(loc)``. The
deploy mode selects which Gaussian ``(loc, scale)`` is:

- ``bcf``: the product of the policy's and the prior's Gaussians (``fusion="product"``), or
  the two experts' actions weighed by the product's precision share (``fusion="blend"``,
  :func:`bcf_trl.fusion.blend_actions`);
- ``policy``: the ensemble's moment-matched Gaussian alone;
- ``prior``: none; the controller's own action on the noiseless sensors.

Faults stay visible and never reach the env:

- ``fallback``: the ensemble's output was not finite; the step acts on the
  prior's Gaussian alone.
- ``prior_invalid``: the controller returned NaN / inf or read a NaN / inf
  sensor (``("prior_info", "invalid")``); the step acts on the policy's
  Gaussian alone.
- ``safe_stop``: neither Gaussian is usable (or, as a last line of defence,
  the action came out non-finite); the action is the zero command, which is
  zero velocity in both tasks.

Training and evaluation count each kind.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.envs.utils import ExplorationType, exploration_type

from bcf_trl.core.exceptions import ConfigError
from bcf_trl.modules.ensemble import EnsembleActor, EnsembleGaussians
from bcf_trl.modules.fusion import (
    ACTION_SPREADS,
    FUSION_RULES,
    MIN_DISAGREEMENT,
    POLICY_SPREADS,
    SHARE_REDUCTIONS,
    FusionModule,
    action_variance,
    blend_actions,
    check_share_gate,
    gate_share,
    reduce_share,
)
from bcf_trl.modules.novelty import ObservationNovelty
from bcf_trl.priors.base import ControlPrior, PriorGaussian
from bcf_trl.priors.validity import INVALID

DEPLOY_MODES = ("bcf", "policy", "prior")


class BCFGaussians(NamedTuple):
    """What :meth:`BCFPolicy.gaussians` computes for one step.

    Attributes:
        ensemble: the members' Gaussians and their mixture.
        prior: the control prior's Gaussian and diagnostics.
        loc, scale: the pre-squash Gaussian acted on, ``[*batch, act]``.
        prior_share: the prior's fraction of the fused precision (0 in ``policy`` mode).
        fallback: ``[*batch, 1]`` bool, True where the ensemble was not finite
            and the prior's Gaussian was used instead.

    Where the prior is invalid too (:attr:`safe_stop`), ``loc`` is 0: the
    deterministic action is the zero command, and :meth:`BCFPolicy.forward`
    emits it under exploration as well.
    """

    ensemble: EnsembleGaussians
    prior: PriorGaussian
    loc: torch.Tensor
    scale: torch.Tensor
    prior_share: torch.Tensor
    fallback: torch.Tensor

    @property
    def prior_invalid(self) -> torch.Tensor:
        """``[*batch, 1]`` bool: the prior's Gaussian was not usable (see ``ControlPrior``)."""
        return prior_invalid(self.prior)

    @property
    def safe_stop(self) -> torch.Tensor:
        """``[*batch, 1]`` bool: neither Gaussian was usable; the action is the zero command."""
        return self.fallback & self.prior_invalid


def prior_invalid(prior: PriorGaussian) -> torch.Tensor:
    """``[*batch, 1]`` bool from the prior's ``invalid`` diagnostic (False if it has none)."""
    flag = prior.info.get(INVALID)
    if flag is None:
        return torch.zeros(prior.loc.shape[:-1] + (1,), dtype=torch.bool, device=prior.loc.device)
    return flag.unsqueeze(-1)


def squash_sample(loc: torch.Tensor, scale: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
    """``tanh(u)`` with ``u ~ N(loc, scale^2)`` under RANDOM exploration, else ``tanh(loc)``."""
    if exploration_type() == ExplorationType.RANDOM:
        noise = torch.randn(loc.shape, generator=generator, dtype=loc.dtype, device=loc.device)
        return torch.tanh(loc + scale * noise)
    return torch.tanh(loc)


class PriorPolicyModes:
    """The deploy mode and the prior's fusion space of a collector policy that holds a control ``prior``.

    A subclass lists its deploy modes in ``modes``; setting ``mode`` to another is a ConfigError.
    """

    modes: tuple[str, ...] = DEPLOY_MODES
    prior: Any
    _mode: str

    @property
    def prior_space(self) -> str:
        """Where the prior's Gaussian meets the policy's (the prior's ``space``)."""
        return self.prior.space

    @property
    def mode(self) -> str:
        return self._mode

    @mode.setter
    def mode(self, value: str) -> None:
        if value not in self.modes:
            raise ConfigError(f"mode: expected one of {self.modes}, got {value!r}")
        self._mode = value


class BCFPolicy(PriorPolicyModes, TensorDictModuleBase):
    """Bayesian Controller Fusion as a TorchRL policy.

    Args:
        ensemble_actor: computes ``ensemble_*`` and ``policy_loc/policy_scale``.
        prior: the Monte-Carlo control prior, writes ``prior_loc/prior_scale`` and its
            Gaussian in the fusion space (its ``space``, ``prior_space`` here).
        mode: deploy mode, one of ``bcf``, ``policy``, ``prior``.
        fusion: how ``bcf`` mode acts (:data:`bcf_trl.fusion.FUSION_RULES`): ``product`` executes
            ``tanh`` of the fused Gaussian (sampled under exploration); ``blend`` executes
            ``s * a_prior + (1 - s) * tanh(u_policy)`` with ``s`` the prior's share of the fused
            precision, ``a_prior`` the prior's mean action and ``u_policy`` the ensemble's mean (under
            exploration: a sample of each expert's own Gaussian, the prior's clipped to [-1, 1]).
        policy_spread: the policy's std in the product (:data:`bcf_trl.fusion.POLICY_SPREADS`): the
            mixture's (``mixture``) or the members' disagreement alone (``disagreement``), or
            (``action_disagreement``) a share from action units: the std over members of each member's
            mean executed action against the prior's action std, or (``action_mixture``) the ensemble's
            predictive std of the executed action (the members' own action variance averaged, plus their
            disagreement's); the fused mean is then ``mu_policy + share * (mu_prior - mu_policy)`` in the
            pre-squash space.
        share_reduce: ``none`` (each action dimension its own prior share, the paper's product) or one
            share for the whole action, the ``max`` or the ``mean`` of the dimensions' shares, or
            (``pooled``) ``sum(var_policy) / sum(var_policy + var_prior)`` over the dimensions, or (``task``) the
            same sums weighted by the controller's ``task_weight(sensors)`` (the end-effector velocity's variances)
            (:data:`bcf_trl.fusion.SHARE_REDUCTIONS`, :func:`bcf_trl.fusion.reduce_share`); the fused mean is then
            ``mu_policy + share * (mu_prior - mu_policy)`` in the pre-squash space.
        share_gate: ``None`` (the product's share, ``sigma^2 / (sigma^2 + sigma_prior^2)``) or ``(low, high)``:
            the prior's share is a piecewise-linear gate on the policy's action-units spread (one of
            :data:`bcf_trl.fusion.ACTION_SPREADS`), 0 at or below ``low``, 1 at or above ``high``
            (:func:`bcf_trl.fusion.gate_share`; thresholds from ``recipes/calibrate_gate.py``). Applied before
            ``share_reduce``.
        ood_gate: ``None`` or ``(low, high)``: a floor on the prior's share, the same piecewise-linear gate on
            the largest action dimension's ``action_disagreement`` (a detector of states unlike those the policy
            learned on, its thresholds quantiles of that spread on the training distribution:
            ``recipes/calibrate_gate.py --as-ood-gate``); the share is ``max(share, gate)``, after ``share_reduce``.
        novelty: ``None`` or an :class:`bcf_trl.modules.novelty.ObservationNovelty`: a detector of unfamiliar
            observations that chooses which spread decides the share. With ``g`` its gate (0 familiar, 1 novel),
            the share is ``g * share + (1 - g) * share_familiar``, ``share_familiar`` the action-units share of the
            members' disagreement about the executed action (``action_disagreement``): where the observation is
            like the training distribution's, members that agree about the action they execute (saturated ones
            included) are sure; elsewhere the configured spread decides. Needs ``share_reduce='none'``; applied
            before ``ood_gate``. Calibrated after training (``deployment.novelty_gate``).

    Writes ``action`` (always finite, in [-1, 1]), ``loc``/``scale`` (the
    pre-squash Gaussian acted on), ``prior_share`` (the prior's fraction of
    the fused precision; 1 in ``prior`` mode, 0 in ``policy`` mode) and
    ``fallback``, ``prior_invalid`` and ``safe_stop`` (``[*batch, 1]`` bool each,
    see the module docstring).
    """

    def __init__(
        self,
        ensemble_actor: EnsembleActor,
        prior: ControlPrior,
        mode: str = "bcf",
        fusion: str = "product",
        policy_spread: str = "mixture",
        share_reduce: str = "none",
        share_gate: Sequence[float] | None = None,
        ood_gate: Sequence[float] | None = None,
        novelty: ObservationNovelty | None = None,
    ) -> None:
        super().__init__()
        if policy_spread not in POLICY_SPREADS:
            raise ConfigError(f"policy_spread: expected one of {POLICY_SPREADS}, got {policy_spread!r}")
        self.policy_spread = policy_spread
        self.share_gate = check_share_gate(share_gate)
        if self.share_gate is not None and policy_spread not in ACTION_SPREADS:
            raise ConfigError(
                f"share_gate: gates a spread in action units; policy_spread must be one of {ACTION_SPREADS}, got {policy_spread!r}"
            )
        self.ensemble_actor = ensemble_actor
        self.prior = prior
        self.set_deployment(share_reduce, ood_gate, fusion, novelty)
        self.fusion = FusionModule()
        self.mode = mode
        self.in_keys = list(dict.fromkeys([*ensemble_actor.in_keys, *prior.in_keys]))
        self.out_keys = [
            *ensemble_actor.out_keys,
            *prior.out_keys,
            "loc",
            "scale",
            "prior_share",
            "fallback",
            "prior_invalid",
            "safe_stop",
            "action",
        ]

    def set_deployment(
        self,
        share_reduce: str,
        ood_gate: Sequence[float] | None,
        fusion: str | None = None,
        novelty: ObservationNovelty | None = None,
    ) -> None:
        """Sets the deployment: ``share_reduce``, ``ood_gate``, ``novelty`` (None: none) and, unless None,
        ``fusion`` (see the class docstring), checked together as the constructor checks them."""
        if fusion is not None and fusion not in FUSION_RULES:
            raise ConfigError(f"fusion: expected one of {FUSION_RULES}, got {fusion!r}")
        if share_reduce not in SHARE_REDUCTIONS:
            raise ConfigError(f"share_reduce: expected one of {SHARE_REDUCTIONS}, got {share_reduce!r}")
        if self.share_gate is not None and share_reduce in ("pooled", "task"):
            raise ConfigError(f"share_reduce: {share_reduce!r} reads the experts' variances, which a share_gate replaces; use none or max")
        if share_reduce == "task" and not callable(getattr(self.prior.controller, "task_weight", None)):
            raise ConfigError(
                f"share_reduce: 'task' needs a controller that says how far each action moves the task "
                f"(a task_weight(sensors) method, as the reacher's have); {type(self.prior.controller).__name__} has none"
            )
        if novelty is not None and not isinstance(novelty, ObservationNovelty):
            raise ConfigError(f"novelty: expected an ObservationNovelty or None, got {type(novelty).__name__}")
        if novelty is not None and share_reduce != "none":
            raise ConfigError(f"novelty: a novelty detector mixes per-dimension shares; share_reduce must be none, got {share_reduce!r}")
        ood_gate = check_share_gate(ood_gate, "ood_gate")
        if fusion is not None:
            self.fusion_rule = fusion
        self.share_reduce, self.ood_gate, self.novelty = share_reduce, ood_gate, novelty

    def gaussians(
        self,
        tensordict: TensorDictBase,
        mode: str | None = None,
        generator: torch.Generator | None = None,
        noise: Mapping[NestedKey, torch.Tensor] | None = None,
        sync: bool = True,
    ) -> BCFGaussians:
        """Every Gaussian of one BCF step, on tensors; ``tensordict`` is read, not written.

        Args:
            tensordict: holds ``in_keys`` (the observation and the prior's sensors).
            mode: ``bcf`` or ``policy`` (default: the policy's mode; ``prior``
                mode has no Gaussian, see :meth:`forward`).
            generator: the prior's sensor-noise generator for this call (default: its own).
            noise: the prior's standard-normal draws (see ``ControlPrior.sample_noise``).
            sync: ``False`` computes the fallback without host syncs (always
                masking), so that the step traces into one ``torch.compile``
                graph; the values are the same.

        Returns:
            The ensemble's and the prior's Gaussians, and ``loc``/``scale``/
            ``prior_share``/``fallback`` of the mode, with the prior's
            Gaussian in place of the policy's where the ensemble is not finite,
            the policy's in place of the fused one where the prior is invalid,
            and ``loc`` 0 (the zero command) where both are.
        """
        mode = self._mode if mode is None else mode
        if mode not in ("bcf", "policy"):
            raise ConfigError(f"mode: gaussians() takes 'bcf' or 'policy', got {mode!r}")
        ensemble = self.ensemble_actor.gaussians(tensordict.get(self.ensemble_actor.in_keys[0]), sync=sync)
        prior = self.prior.moments(tensordict, generator, noise)
        if mode == "bcf":
            spread = ensemble.policy_scale
            if self.policy_spread == "disagreement":
                spread = ensemble.ensemble_loc.std(-2, unbiased=False).clamp_min(MIN_DISAGREEMENT)
            loc, scale, share = self.fusion.fuse(ensemble.policy_loc, spread, prior.presquash_loc, prior.presquash_scale)
            policy_var, prior_var = spread.square(), prior.presquash_scale.square()
            # The members' disagreement about the executed action (Gauss-Hermite moments of every member), once
            # for the steps that read it: the action-disagreement share, the novelty detector's familiar share and
            # the out-of-distribution floor.
            action_disagreement = (
                action_variance(ensemble.ensemble_loc, ensemble.ensemble_scale, "action_disagreement")
                if self.policy_spread == "action_disagreement" or self.novelty is not None or self.ood_gate is not None
                else None
            )
            if self.policy_spread in ACTION_SPREADS:
                # Both spreads in action units: where the members' mean actions agree (saturated members
                # included), the policy is sure, whatever their pre-squash stds.
                policy_var = (
                    action_disagreement
                    if self.policy_spread == "action_disagreement"
                    else action_variance(ensemble.ensemble_loc, ensemble.ensemble_scale, self.policy_spread)
                )
                prior_var = prior.scale.square().to(policy_var.dtype)
                if self.share_gate is None:
                    share = (policy_var / (policy_var + prior_var)).to(loc.dtype)
                else:
                    share = gate_share(policy_var.sqrt(), *self.share_gate).to(loc.dtype)
            if self.share_reduce != "none":
                # One share for the whole action: a command whose joints come from two controllers in
                # different proportions is a third controller that neither expert vouches for.
                task_weight = self.prior.controller.task_weight(tensordict) if self.share_reduce == "task" else None
                share = reduce_share(share, policy_var, prior_var, self.share_reduce, task_weight).to(loc.dtype)
            if self.novelty is not None:
                # Familiar observations: the members' agreement about the executed action says the policy is sure
                # (their pre-squash stds count saturated members as unsure); novel ones keep the configured spread.
                prior_action_var = prior.scale.square().to(action_disagreement.dtype)
                familiar = (action_disagreement / (action_disagreement + prior_action_var)).to(loc.dtype)
                novel = self.novelty(tensordict.get(self.ensemble_actor.in_keys[0])).to(loc.dtype)
                share = novel * share + (1.0 - novel) * familiar
            if self.ood_gate is not None:
                # Wherever the members disagree about the executed action more than they did on the training
                # distribution, the prior's share rises to 1 whatever the product says.
                floor = gate_share(action_disagreement.amax(-1, keepdim=True).sqrt(), *self.ood_gate).to(loc.dtype)
                share = torch.maximum(share, floor)
            if (
                self.policy_spread in ACTION_SPREADS
                or self.share_reduce != "none"
                or self.ood_gate is not None
                or self.novelty is not None
            ):
                # The share is no longer the product's own: the fused mean moves from the policy's
                # toward the prior's by it (the product's mean, had the share been left alone).
                loc = ensemble.policy_loc + share * (prior.presquash_loc - ensemble.policy_loc)
        else:
            loc, scale = ensemble.policy_loc, ensemble.policy_scale
            share = torch.zeros_like(loc)
        fallback = ~ensemble.finite
        if not sync or not ensemble.all_finite:
            finite = ensemble.finite
            loc = torch.where(finite, loc, prior.presquash_loc)
            scale = torch.where(finite, scale, prior.presquash_scale)
            share = torch.where(finite, share, torch.ones_like(share))
        invalid = prior_invalid(prior)
        if not sync or bool(invalid.any()):
            # The policy alone where the prior broke; the zero command where both did.
            policy_ok = ensemble.finite & invalid
            loc = torch.where(policy_ok, ensemble.policy_loc, loc)
            scale = torch.where(policy_ok, ensemble.policy_scale, scale)
            share = torch.where(invalid, torch.zeros_like(share), share)
            loc = torch.where(fallback & invalid, torch.zeros_like(loc), loc)
        return BCFGaussians(ensemble, prior, loc, scale, share, fallback)

    def executed_action(self, out: BCFGaussians, mode: str | None = None, generator: torch.Generator | None = None) -> torch.Tensor:
        """The action of ``out`` (from :meth:`gaussians` in ``mode``) before the safe-stop check.

        Deterministic unless the exploration type is RANDOM. In ``policy`` mode and under the
        ``product`` rule it is ``tanh`` of ``out.loc`` (or of a sample around it); under the ``blend``
        rule, the experts' actions weighed by ``out.prior_share`` (see the class docstring).
        """
        mode = self._mode if mode is None else mode
        if mode != "bcf" or self.fusion_rule == "product":
            return squash_sample(out.loc, out.scale, generator)
        ensemble, prior = out.ensemble, out.prior
        policy_action = squash_sample(ensemble.policy_loc, ensemble.policy_scale, generator)
        prior_action = prior.loc
        if exploration_type() == ExplorationType.RANDOM:
            noise = torch.randn(prior_action.shape, generator=generator, dtype=prior_action.dtype, device=prior_action.device)
            prior_action = (prior_action + prior.scale * noise).clamp(-1.0, 1.0)
        return blend_actions(policy_action, prior_action, out.prior_share)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self._mode == "prior":
            return self._prior_action(tensordict)
        out = self.gaussians(tensordict)
        action = self.executed_action(out)
        # Neither expert usable, or (last line of defence) a non-finite action.
        stop = out.safe_stop | ~torch.isfinite(action).all(-1, keepdim=True)
        if bool(stop.any()):
            action = torch.where(stop, torch.zeros_like(action), action)
        out.ensemble.write(tensordict)
        out.prior.write(tensordict)
        tensordict.set("loc", out.loc)
        tensordict.set("scale", out.scale)
        tensordict.set("prior_share", out.prior_share)
        tensordict.set("fallback", out.fallback)
        tensordict.set("prior_invalid", out.prior_invalid)
        tensordict.set("safe_stop", stop)
        tensordict.set("action", action)
        return tensordict

    def _prior_action(self, tensordict: TensorDictBase) -> TensorDictBase:
        action, invalid = self.prior.checked_action(tensordict)
        tensordict.set("action", action)
        tensordict.set("prior_share", torch.ones_like(action))
        tensordict.set("fallback", torch.zeros_like(invalid))
        tensordict.set("prior_invalid", invalid)
        tensordict.set("safe_stop", invalid)
        return tensordict
