"""Vectorised ensembles: M networks evaluated in one batched matmul per layer.

Every parameter carries a leading member dimension ``M``; inputs are
``[M, *batch, features]`` (member m sees its own rows). One ``baddbmm`` per
layer replaces a Python loop over members, and the modules stay ordinary
``nn.Module`` objects, so TorchRL's functional machinery (``SACLoss`` stacking
twin critics with ``vmap``, ``SoftUpdate``) works on them unchanged.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictModuleBase
from torch import nn
from torchrl.modules import ProbabilisticActor, TanhNormal, ValueOperator

from bcf_trl.exceptions import ConfigError
from bcf_trl.fusion import mixture_moments


class EnsembleLinear(nn.Module):
    """``M`` independent affine maps ``y_m = x_m W_m + b_m``.

    Initialised member by member exactly like ``nn.Linear`` (uniform in
    ``+-1/sqrt(in_features)``), so an ensemble of one is a drop-in ``nn.Linear``.
    """

    def __init__(self, members: int, in_features: int, out_features: int) -> None:
        super().__init__()
        self.members = members
        self.in_features = in_features
        self.out_features = out_features
        bound = 1.0 / math.sqrt(in_features)
        self.weight = nn.Parameter(torch.empty(members, in_features, out_features).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.empty(members, 1, out_features).uniform_(-bound, bound))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        batch_shape = x.shape[1:-1]
        flat = x.reshape(self.members, -1, self.in_features)
        out = torch.baddbmm(self.bias, flat, self.weight)
        return out.reshape(self.members, *batch_shape, self.out_features)

    def extra_repr(self) -> str:
        return f"members={self.members}, in_features={self.in_features}, out_features={self.out_features}"


class EnsembleMLP(nn.Module):
    """An ensemble of ``M`` MLPs with ReLU hidden layers.

    Args:
        members: ``M``.
        in_features, out_features: input and output sizes.
        hidden: hidden layer widths, e.g. ``(256, 256)``.
    """

    def __init__(self, members: int, in_features: int, out_features: int, hidden: Sequence[int] = (256, 256)) -> None:
        super().__init__()
        sizes = [in_features, *hidden, out_features]
        layers: list[nn.Module] = []
        for i, (fan_in, fan_out) in enumerate(zip(sizes[:-1], sizes[1:])):
            layers.append(EnsembleLinear(members, fan_in, fan_out))
            if i < len(sizes) - 2:
                layers.append(nn.ReLU())
        self.layers = nn.Sequential(*layers)
        self.members = members

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        x = inputs[0] if len(inputs) == 1 else torch.cat(inputs, dim=-1)
        return self.layers(x)


class RandomizedPriorMLP(nn.Module):
    """A trainable ensemble plus a fixed, untrained ensemble scaled by ``prior_scale``.

    Randomized prior functions (Osband et al., 2018): the fixed network keeps
    members apart where no data constrains them, so the ensemble stays
    uncertain out of distribution. Its weights are buffers: no optimiser,
    target update or gradient ever touches them.
    """

    def __init__(self, trainable: EnsembleMLP, prior: EnsembleMLP, prior_scale: float) -> None:
        super().__init__()
        if prior_scale <= 0:
            raise ConfigError(f"prior_fn_scale: must be > 0, got {prior_scale}")
        self.trainable = trainable
        self.prior_scale = prior_scale
        self.prior = prior
        for name, param in list(prior.named_parameters()):
            module_path, _, leaf = name.rpartition(".")
            owner = prior.get_submodule(module_path) if module_path else prior
            delattr(owner, leaf)
            owner.register_buffer(leaf, param.detach().clone())

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            prior_out = self.prior(*inputs)
        return self.trainable(*inputs) + self.prior_scale * prior_out


def make_actor_network(
    members: int,
    obs_dim: int,
    action_dim: int,
    hidden: Sequence[int] = (256, 256),
    prior_fn_scale: float | None = None,
) -> nn.Module:
    """The ensemble's Gaussian head: ``[M, *batch, obs] -> (loc, scale)``, each ``[M, *batch, act]``.

    ``scale`` goes through TorchRL's ``NormalParamExtractor`` (biased softplus),
    as in TorchRL's SAC recipe.
    """
    net: nn.Module = EnsembleMLP(members, obs_dim, 2 * action_dim, hidden)
    if prior_fn_scale is not None:
        net = RandomizedPriorMLP(net, EnsembleMLP(members, obs_dim, 2 * action_dim, hidden), prior_fn_scale)
    return nn.Sequential(net, NormalParamExtractor())


def make_ensemble_actor(
    actor_network: nn.Module,
    action_spec,
    observation_key: str = "observation",
) -> ProbabilisticActor:
    """A TorchRL ``ProbabilisticActor`` over the ensemble, for the loss.

    Its input is ``[M, B, obs]`` (each member its own batch); its
    distribution is a ``TanhNormal`` per member, as in stock SAC.
    """
    module = TensorDictModule(actor_network, in_keys=[observation_key], out_keys=["loc", "scale"])
    return ProbabilisticActor(
        module=module,
        in_keys=["loc", "scale"],
        spec=action_spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": -1.0, "high": 1.0},
        return_log_prob=False,
    )


def make_ensemble_critic(
    members: int,
    obs_dim: int,
    action_dim: int,
    hidden: Sequence[int] = (256, 256),
    observation_key: str = "observation",
) -> ValueOperator:
    """Member-wise Q networks ``Q_m(s, a)``: ``[M, B, obs] x [M, B, act] -> [M, B, 1]``.

    The loss stacks two copies (twin critics) and their targets.
    """
    return ValueOperator(
        EnsembleMLP(members, obs_dim + action_dim, 1, hidden),
        in_keys=[observation_key, "action"],
        out_keys=["state_action_value"],
    )


class EnsembleActor(TensorDictModuleBase):
    """Evaluates all members on one observation batch and moment-matches them.

    Reads ``observation`` ``[*batch, obs]``; writes ``ensemble_loc`` and
    ``ensemble_scale`` of shape ``[*batch, M, act]`` (the member dimension
    leads the per-sample dims; TensorDict requires the batch dims first), and
    ``policy_loc``/``policy_scale`` ``[*batch, act]``, the mixture's moments.

    Args:
        actor_network: the module from :func:`make_actor_network` (shared with the loss).
        members: ``M``.
    """

    def __init__(self, actor_network: nn.Module, members: int, observation_key: str = "observation") -> None:
        super().__init__()
        self.actor_network = actor_network
        self.members = members
        self.in_keys = [observation_key]
        self.out_keys = ["ensemble_loc", "ensemble_scale", "policy_loc", "policy_scale"]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        obs = tensordict.get(self.in_keys[0])
        loc, scale = self.actor_network(obs.unsqueeze(0).expand(self.members, *obs.shape))
        loc, scale = loc.movedim(0, -2), scale.movedim(0, -2)
        tensordict.set("ensemble_loc", loc)
        tensordict.set("ensemble_scale", scale)
        # NaN and inf survive the sum, so one reduction checks both tensors.
        finite = torch.isfinite(loc + scale).all(-1).all(-1)
        if not bool(finite.all()):
            # Non-finite members must not poison mixture_moments' input checks;
            # the policy replaces those samples by the prior (see BCFPolicy).
            loc = torch.where(finite[..., None, None], loc, torch.zeros_like(loc))
            scale = torch.where(finite[..., None, None], scale, torch.ones_like(scale))
        policy_loc, policy_scale = mixture_moments(loc, scale, dim=-2)
        tensordict.set("policy_loc", policy_loc)
        tensordict.set("policy_scale", policy_scale)
        tensordict.set("policy_finite", finite.unsqueeze(-1))
        return tensordict
