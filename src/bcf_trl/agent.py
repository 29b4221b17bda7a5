"""Builds the BCF agent from a configuration: networks, prior, policy, loss, optimiser.

The configuration is a plain nested mapping (hydra's, converted), with the
keys documented in ``recipes/config/config.yaml``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn
from torchrl.envs import EnvBase
from torchrl.objectives import SoftUpdate, ValueEstimators

from bcf_trl.ensemble import EnsembleActor, make_actor_network, make_ensemble_actor, make_ensemble_critic
from bcf_trl.losses import EnsembleSACLoss
from bcf_trl.policies import BCFPolicy
from bcf_trl.priors import ControlPrior, make_controller


@dataclass
class Agent:
    """Everything that is trained or acts, wired together."""

    actor_network: nn.Module
    policy: BCFPolicy
    loss: EnsembleSACLoss
    optimiser: torch.optim.Optimizer
    target_updater: SoftUpdate

    def state_dict(self) -> dict[str, Any]:
        return {"loss": self.loss.state_dict(), "optimiser": self.optimiser.state_dict()}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self.loss.load_state_dict(state["loss"])
        self.optimiser.load_state_dict(state["optimiser"])


def sensor_noise(cfg: Mapping[str, Any]) -> float | dict:
    """The ``sigma_model`` option: one value, or a mapping of sensor name to value."""
    value = cfg["sigma_model"]
    if isinstance(value, Mapping):
        return {("sensors", name): v for name, v in value.items()}
    return value


def make_prior(cfg: Mapping[str, Any], env: EnvBase) -> ControlPrior:
    """The Monte-Carlo control prior of ``cfg.prior`` for ``env``."""
    controller = make_controller(cfg["prior"]["name"], env, **dict(cfg["prior"].get("options") or {}))
    return ControlPrior(
        controller,
        sigma_d=cfg["sigma_d"],
        sigma_model=sensor_noise(cfg),
        num_samples=cfg["mc_samples"],
        space=cfg["prior_space"],
    )


def make_optimiser(params, lr: float) -> torch.optim.Optimizer:
    """Adam; fused on CPU, where it is several times faster than the foreach kernels."""
    return torch.optim.Adam(params, lr=lr, fused=True)


def make_agent(cfg: Mapping[str, Any], env: EnvBase) -> Agent:
    """Builds the ensemble, the prior, the BCF policy and the ensemble SAC loss.

    Args:
        cfg: the run configuration (see ``recipes/config/config.yaml``).
        env: an environment of the task, for shapes, specs and the prior's constants.
    """
    members = cfg["members"]
    obs_dim = env.observation_spec["observation"].shape[-1]
    action_spec = env.action_spec
    action_dim = action_spec.shape[-1]
    unbatched_spec = action_spec[(0,) * len(env.batch_size)] if env.batch_size else action_spec
    network = cfg["network"]
    actor_network = make_actor_network(
        members, obs_dim, action_dim, tuple(network["actor_hidden"]), prior_fn_scale=network.get("prior_fn_scale")
    )
    policy = BCFPolicy(EnsembleActor(actor_network, members), make_prior(cfg, env), mode="bcf")
    optim = cfg["optim"]
    loss = EnsembleSACLoss(
        make_ensemble_actor(actor_network, unbatched_spec),
        make_ensemble_critic(members, obs_dim, action_dim, tuple(network["critic_hidden"])),
        members=members,
        action_spec=unbatched_spec,
        alpha_init=optim["alpha_init"],
        loss_function=optim["loss_function"],
        target_entropy="auto" if optim.get("target_entropy") is None else float(optim["target_entropy"]),
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=optim["gamma"])
    return Agent(
        actor_network=actor_network,
        policy=policy,
        loss=loss,
        optimiser=make_optimiser(loss.parameters(), optim["lr"]),
        target_updater=SoftUpdate(loss, tau=1.0 - optim["polyak"]),
    )
