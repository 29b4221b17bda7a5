"""Bayesian Controller Fusion (DESIGN §2): an ensemble of M SAC agents whose
mixture is fused with the control prior's Gaussian, to explore and to deploy."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from torch import nn
from torchrl.envs import EnvBase
from torchrl.objectives import SoftUpdate, ValueEstimators

from bcf_trl.algorithms._base import Algorithm
from bcf_trl.algorithms.agent import BCF_DIAGNOSTICS, Agent, make_optimiser, make_prior
from bcf_trl.core.checkpoint import network_options
from bcf_trl.modules.ensemble import EnsembleActor, make_actor_network, make_ensemble_actor, make_ensemble_critic
from bcf_trl.modules.novelty import ObservationNovelty
from bcf_trl.modules.policy import BCFPolicy
from bcf_trl.objectives.losses import EnsembleSACLoss


def unbatched_action_spec(env: EnvBase):
    """The action spec of one world of ``env``."""
    spec = env.action_spec
    return spec[(0,) * len(env.batch_size)] if env.batch_size else spec


def target_entropy(cfg: Mapping[str, Any]) -> str | float:
    """``optim.target_entropy``: ``"auto"`` (SAC's ``-|A|``) when null, else the number."""
    value = cfg["optim"].get("target_entropy")
    return "auto" if value is None else float(value)


def actor_and_sac_loss(
    cfg: Mapping[str, Any], env: EnvBase, members: int, loss_class: type[EnsembleSACLoss] = EnsembleSACLoss, **loss_kwargs: Any
) -> tuple[nn.Module, EnsembleSACLoss]:
    """The actor network of ``members`` members and the ensemble SAC loss around it, from ``cfg.network`` and ``cfg.optim``.

    Args:
        cfg: the run configuration.
        env: an env of the task (shapes and the action spec).
        members: the ensemble size (1 for the single-agent baselines).
        loss_class: :class:`EnsembleSACLoss` or a subclass (KL, IBRL).
        **loss_kwargs: extra arguments of ``loss_class``.
    """
    obs_dim = env.observation_spec["observation"].shape[-1]
    action_dim = env.action_spec.shape[-1]
    spec = unbatched_action_spec(env)
    network, optim = network_options(cfg), cfg["optim"]
    actor_network = make_actor_network(
        members, obs_dim, action_dim, tuple(network["actor_hidden"]), prior_fn_scale=network.get("prior_fn_scale")
    )
    loss = loss_class(
        make_ensemble_actor(actor_network, spec),
        make_ensemble_critic(
            members, obs_dim, action_dim, tuple(network["critic_hidden"]), layer_norm=network["critic_layer_norm"]
        ),
        members=members,
        bc_weight=float(optim.get("bc_weight", 0.0)),
        action_spec=spec,
        alpha_init=optim["alpha_init"],
        loss_function=optim["loss_function"],
        target_entropy=target_entropy(cfg),
        fixed_alpha=bool(optim.get("fixed_alpha", False)),  # files written before the option tuned alpha
        # TorchRL's loop in place of vmap over the twin critics: vmap's per-call bookkeeping is a fifth of a
        # one-agent update at batch 100, while an ensemble's larger products hide it.
        deactivate_vmap=bool(optim.get("loop_critics", False)),
        **loss_kwargs,
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=optim["gamma"])
    return actor_network, loss


def fusion_options(cfg: Mapping[str, Any]) -> dict[str, Any]:
    """``BCFPolicy``'s ``fusion``, ``policy_spread``, ``share_reduce``, ``share_gate``, ``ood_gate`` and ``novelty`` from ``cfg``;
    files written before the options existed fused the paper's way (product, mixture std, a share per dimension,
    no gate)."""
    return {
        "fusion": cfg.get("fusion", "product"),
        "policy_spread": cfg.get("policy_spread", "mixture"),
        "share_reduce": cfg.get("share_reduce", "none"),
        "share_gate": cfg.get("share_gate"),  # BCFPolicy reads [low, high] (check_share_gate)
        "ood_gate": cfg.get("ood_gate"),
        # The detector's reference observations, calibrated after training (deployment.novelty_gate).
        "novelty": ObservationNovelty.from_record(cfg["novelty"]) if cfg.get("novelty") else None,
    }


def build(cfg: Mapping[str, Any], env: EnvBase) -> Agent:
    """The ensemble, the prior, the BCF policy and the ensemble SAC loss.

    Args:
        cfg: the run configuration (see ``recipes/config/config.yaml``).
        env: an environment of the task, for shapes, specs and the prior's constants.
    """
    members = cfg["members"]
    actor_network, loss = actor_and_sac_loss(cfg, env, members)
    policy = BCFPolicy(
        EnsembleActor(actor_network, members), make_prior(cfg, env), mode="bcf", **fusion_options(cfg)
    )
    optim = cfg["optim"]
    return Agent(
        actor_network=actor_network,
        policy=policy,
        loss=loss,
        optimiser=make_optimiser(loss.parameters(), optim["lr"]),
        target_updater=SoftUpdate(loss, tau=1.0 - optim["polyak"]),
        members=members,
        diagnostics=BCF_DIAGNOSTICS,
    )


ALGORITHM = Algorithm(name="bcf", build=build, modes=("policy", "bcf", "prior"), deployed="bcf")
