"""The agent the Trainer runs, and its builder: the algorithm named by ``cfg.algo.name``.

The configuration is a plain nested mapping (hydra's, converted), with the
keys documented in ``recipes/config/config.yaml``. Each algorithm of
:mod:`bcf_trl.algorithms` builds an :class:`Agent`; the Trainer only talks to
that interface, so one training loop serves every algorithm.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.envs import EnvBase, Transform
from torchrl.objectives import LossModule, SoftUpdate

from bcf_trl.exceptions import ConfigError, with_field_prefix
from bcf_trl.priors import ControlPrior, make_controller

# What every loss reads; an agent adds its own keys (``Agent.transition_keys``).
TRANSITION_KEYS: tuple[NestedKey, ...] = (
    "observation",
    "action",
    ("next", "observation"),
    ("next", "reward"),
    ("next", "done"),
    ("next", "terminated"),
    ("next", "truncated"),
)

# BCF's training diagnostics: policy entry -> (logged name, reduction over frames).
BCF_DIAGNOSTICS: dict[NestedKey, tuple[str, str]] = {
    "policy_scale": ("policy_scale", "mean"),
    "prior_share": ("prior_share", "mean"),
    "fallback": ("fallbacks", "sum"),
}


@dataclass
class Agent:
    """Everything that is trained or acts, wired together.

    Attributes:
        actor_network: the actor's network (shared by the policy and the loss).
        policy: the collector's policy; it has a ``mode`` (the deploy modes of its algorithm).
        loss: a TorchRL ``LossModule`` whose output's ``loss_*`` entries are summed and minimised.
        optimiser, target_updater: one Adam over the loss's parameters, the Polyak update.
        members: the leading batch dimension the loss takes (``[members, B]`` per update).
        transition_keys: entries the loss reads beyond :data:`TRANSITION_KEYS`.
        action_key: the policy's entry stored as the buffer's ``action`` (the
            residual policy stores its own action, not the executed one).
        diagnostics: policy entries averaged (``mean``) or counted (``sum``)
            over the collected frames and logged as ``train/<name>``.
        annotate: adds entries to a collected batch before it is stored (e.g.
            the prior at ``s'``); ``None`` stores it as collected.
        env_transform: a picklable factory of a transform appended to the
            training envs (e.g. one that shows the policy the last reward).
        set_frames: told the frame count before each batch and evaluation
            (schedules, random initial frames); ``None`` when nothing depends on it.
    """

    actor_network: nn.Module
    policy: TensorDictModuleBase
    loss: LossModule
    optimiser: torch.optim.Optimizer
    target_updater: SoftUpdate
    members: int = 1
    transition_keys: tuple[NestedKey, ...] = ()
    action_key: NestedKey = "action"
    diagnostics: Mapping[NestedKey, tuple[str, str]] = field(default_factory=dict)
    annotate: Callable[[TensorDictBase], TensorDictBase] | None = None
    env_transform: Callable[[], Transform] | None = None
    set_frames: Callable[[int], None] | None = None

    def state_dict(self) -> dict[str, Any]:
        return {"loss": self.loss.state_dict(), "optimiser": self.optimiser.state_dict()}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self.loss.load_state_dict(state["loss"])
        self.optimiser.load_state_dict(state["optimiser"])

    def transition(self, data: TensorDictBase, extra_keys: tuple[NestedKey, ...] = ()) -> TensorDictBase:
        """What the buffer stores of a flat collected batch: the loss's keys, ``action_key`` as ``action``.

        Args:
            data: flat transitions (n-step ones with ``optim.n_steps`` > 1).
            extra_keys: keys the trainer adds (``steps_to_next_obs`` of n-step targets).
        """
        if self.annotate is not None:
            data = self.annotate(data)
        keys = [k for k in TRANSITION_KEYS if k != "action"] + list(self.transition_keys) + list(extra_keys)
        stored = data.select(*keys, self.action_key)
        if self.action_key != "action":
            stored.rename_key_(self.action_key, "action")
        return stored

    def tell_frames(self, frames: int) -> None:
        """Passes the frame count to the agent's schedules (a no-op for most algorithms)."""
        if self.set_frames is not None:
            self.set_frames(frames)


def sensor_noise(cfg: Mapping[str, Any]) -> float | dict:
    """The ``sigma_model`` option: one value, or a mapping of sensor name to value."""
    value = cfg["sigma_model"]
    if isinstance(value, Mapping):
        return {("sensors", name): v for name, v in value.items()}
    return value


def make_prior(cfg: Mapping[str, Any], env: EnvBase) -> ControlPrior:
    """The Monte-Carlo control prior of ``cfg.prior`` for ``env``."""
    try:
        controller = make_controller(cfg["prior"]["name"], env, **dict(cfg["prior"].get("options") or {}))
    except ConfigError as err:  # the controller names its option; the run knows it as prior.options.<name>
        raise with_field_prefix(err, "prior" if str(err).startswith("prior") else "prior.options.") from err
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
    """Builds the agent of ``cfg.algo.name`` (see :mod:`bcf_trl.algorithms`).

    Args:
        cfg: the run configuration (see ``recipes/config/config.yaml``).
        env: an environment of the task, for shapes, specs and the prior's constants.
    """
    from bcf_trl.algorithms import get_algorithm

    return get_algorithm(cfg["algo"]["name"]).build(cfg, env)
