"""A trained agent as a plain function for a robot's control loop: numpy in, numpy out.

>>> robot = load("results/nav/bcf/policy.pt")        # a deploy file, or a training checkpoint.pt
>>> action, info = robot.act({"observation": obs, "laser": ranges, "goal_polar": goal})

What is loaded. :func:`load` reads a training checkpoint or the deploy file
:func:`export` (``recipes/export.py``) writes from one: the configuration and
only the weights the deployed controller reads, a few MB (2.9 MB for BCF
with ten members of 256x256). A BCF agent becomes a :class:`DeployedBCF`
(modes ``bcf``, ``policy``, ``prior``, described below); a baseline (sac,
residual, kl, corerl, mcf, ibrl) a
:class:`~bcf_trl.deploy.baselines.DeployedBaseline` with the same calling
convention and sensor checks (modes ``policy``, the algorithm's deployed
controller, and ``prior``; see :mod:`bcf_trl.deploy.baselines`).

What the caller passes. ``sensors`` maps names to arrays: ``"observation"``,
the policy input exactly as the task env builds it (19 values for ``nav``, 20
for ``panda``), plus every raw sensor the control prior reads, by the name of
its ``("sensors", name)`` entry in the env (e.g. ``laser`` and ``goal_polar``
for the navigation priors, ``qpos`` and ``goal_pos`` for the Panda priors;
``required`` lists them). The
observation is not rebuilt from the sensors: the robot's driver already
produces it for the policy, and rebuilding it here would duplicate the task's
normalisation. Other sensors of the task (e.g. ``qvel``) are accepted and
ignored; any other name, a missing name or a wrong shape is a ``ConfigError``.

Loading builds the task env once, unbatched and never stepped, for its specs
and for the constants the controller takes from it (laser geometry, joint
velocity limits, control period).

What BCF's ``act`` returns. ``tanh`` of the chosen pre-squash mean (no sampling):
``bcf`` the product of the policy's and the prior's Gaussians, ``policy`` the
ensemble's moment-matched Gaussian, ``prior`` the controller's own action on
the noiseless sensors. Whatever the mode, ``info`` carries every Gaussian for
logging, so the cost of a call does not depend on the mode beyond one extra
controller call in ``prior`` mode. The action is always finite and within [-1, 1].

Bad sensors. A missing sensor, an unknown name, a wrong shape or a dtype that
is not a real number (bool, complex, text, objects) raises ``ConfigError``
naming the sensor. NaN or inf values are not an error (a real sensor drops
out): the expert that reads them is not acted on, and ``info`` says why
(``nonfinite_sensors`` lists the names, ``reason`` says what was done):

- a non-finite ``observation`` breaks the policy: ``bcf`` and ``policy`` act
  on the prior's Gaussian alone (``fallback`` True);
- a non-finite sensor of the prior (or a controller that returns NaN / inf)
  breaks the prior: ``bcf`` acts on the policy's Gaussian alone, ``prior``
  mode stops (``prior_invalid`` True);
- when neither is usable the action is the zero command, zero velocity in
  both tasks (``safe_stop`` True).

Gradients are never tracked: ``act`` runs under ``torch.inference_mode``.

Monte-Carlo noise. With ``seed`` an integer (the default), the prior's sensor
noise is drawn from a generator re-seeded at every call, so ``act`` is a pure
function of its input: the same sensors give the same action, on the bench
and on the robot. ``seed=None`` draws fresh noise at every call.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from bcf_trl.algorithms import get_algorithm
from bcf_trl.algorithms.agent import make_agent
from bcf_trl.config.validate import deployed_config, validate_task, with_deploy_sigma_d
from bcf_trl.core.checkpoint import load_agent_weights, load_checkpoint
from bcf_trl.core.exceptions import ConfigError
from bcf_trl.deploy.base import OBSERVATION, Deployment, frame_sensors
from bcf_trl.deploy.baselines import DeployedBaseline
from bcf_trl.deploy.cheq import DeployedCHEQ
from bcf_trl.deploy.compiled import CompiledBCFStep
from bcf_trl.deploy.deploy_file import export
from bcf_trl.envs import make_env
from bcf_trl.modules.policy import DEPLOY_MODES, BCFPolicy


class DeployedBCF(Deployment):
    """A BCF policy wrapped for a control loop: one observation in, one action out.

    Args:
        policy: a :class:`~bcf_trl.modules.policy.BCFPolicy` (its trained weights).
        sensor_shapes: the accepted names and their shapes, ``observation`` included.
        seed: seed of the Monte-Carlo sensor noise, re-applied at every call
            (``act`` is then a pure function); ``None`` for fresh noise each call.
        single_thread: run ``act`` with one intra-op thread (see :class:`~bcf_trl.deploy.base.Deployment`).
        compiled: run the step as one ``torch.compile`` graph
            (:class:`~bcf_trl.deploy.compiled.CompiledBCFStep`): about half the
            latency on a small CPU, for 6-31 s of compilation here, once, and
            a C++ compiler on the machine. Values match the eager step to
            float32 rounding.

    Build one with :func:`load` (from a checkpoint or a deploy file), :meth:`from_agent` or :meth:`from_policy`.
    """

    modes = DEPLOY_MODES

    def __init__(
        self,
        policy: BCFPolicy,
        sensor_shapes: Mapping[str, tuple[int, ...]],
        seed: int | None = 0,
        single_thread: bool = True,
        compiled: bool = False,
    ) -> None:
        super().__init__(policy, sensor_shapes, seed=seed, single_thread=single_thread)
        self._step = CompiledBCFStep(policy, self._shapes) if compiled else None

    @classmethod
    def from_policy(
        cls, policy: BCFPolicy, env: Any, seed: int | None = 0, single_thread: bool = True, compiled: bool = False
    ) -> DeployedBCF:
        """Wraps a BCF policy; the sensor names and shapes come from ``env``'s specs.

        Args:
            policy: the policy; its networks and prior are shared, not copied.
            env: an env of the task (batched or not); only its specs are read.
            seed, single_thread, compiled: see :class:`DeployedBCF`.

        Returns:
            The deployment object.
        """
        return super().from_policy(policy, env, seed=seed, single_thread=single_thread, compiled=compiled)

    @property
    def compiled(self) -> bool:
        """Whether ``act`` runs the ``torch.compile``d step."""
        return self._step is not None

    def act(self, sensors: Mapping[str, Any], mode: str = "bcf") -> tuple[np.ndarray, dict[str, Any]]:
        """The deterministic action for one observation.

        Args:
            sensors: ``observation`` and the prior's raw sensors by name (see the module docstring).
            mode: ``bcf`` (default), ``policy`` or ``prior``.

        Returns:
            ``(action, info)``: the action, float32 ``[act]``, finite, in [-1, 1];
            ``info`` with ``policy_loc``, ``policy_scale`` (the ensemble,
            pre-squash; NaN when its output is not finite), ``prior_loc``, ``prior_scale`` (the prior's action
            statistics), ``prior_presquash_loc``, ``prior_presquash_scale`` (the prior's Gaussian
            where it is fused), ``loc``, ``scale`` (the fused Gaussian, pre-squash),
            ``prior_share`` (the prior's share of the fused precision), each
            float32 ``[act]``; ``fallback``, ``prior_invalid``, ``safe_stop``
            (bool each, see the module docstring), ``nonfinite_sensors``
            (names), ``reason`` (None, or why an expert was dropped or the
            robot stopped) and ``prior_info`` (the controller's diagnostics,
            e.g. an IK ``no_solution`` flag).

        Raises:
            ConfigError: an unknown mode, or a missing, unknown, misshapen or
                non-numeric sensor.
        """
        return self._call(sensors, mode)

    # ----------------------------------------------------------- internals
    def _act(self, tensors: dict[str, torch.Tensor], mode: str) -> tuple[np.ndarray, dict[str, Any]]:
        td = self._frame(tensors)
        sensors = {name: tensors[name] for name in self.required[1:]}
        self._reseed()
        # One BCF pass computes every Gaussian reported in info. The tensor-level
        # call leaves a policy shared with a training run (from_agent) untouched:
        # its mode, its prior's generator and the tensordict's entries.
        if self._step is None:
            out = self._policy.gaussians(td, mode="bcf", generator=self._generator)
        else:
            noise = self._prior.sample_noise(td, self._generator)
            out = self._step(tensors[OBSERVATION], sensors, noise)
        ensemble, prior = out.ensemble, out.prior
        policy_broken = not bool(ensemble.finite.all())
        prior_broken = bool(out.prior_invalid.all())
        if mode == "bcf":
            # The policy's or the prior's alone, or 0, where one broke; the fusion rule's action otherwise.
            with set_exploration_type(ExplorationType.DETERMINISTIC):  # act() is deterministic in any context
                action = self._policy.executed_action(out, mode="bcf")
            stop = policy_broken and prior_broken
        elif mode == "policy":
            # The policy's own mean, or the prior's where the ensemble broke (as BCFPolicy does).
            action = torch.tanh(out.loc if policy_broken else ensemble.policy_loc)
            stop = policy_broken and prior_broken
        else:
            action, invalid = self._prior.checked_action(td)
            prior_broken = stop = bool(invalid.all())
        if not bool(torch.isfinite(action).all()):
            # Last line of defence; the zero command is the safe stop.
            action, stop = torch.zeros_like(action), True
        nonfinite = self._nonfinite(tensors)
        if policy_broken:
            nan = torch.full_like(prior.loc, float("nan"))
            policy_loc, policy_scale = nan, nan
        else:
            policy_loc, policy_scale = ensemble.policy_loc, ensemble.policy_scale
        info = {
            "policy_loc": policy_loc.numpy(),
            "policy_scale": policy_scale.numpy(),
            "prior_loc": prior.loc.numpy(),
            "prior_scale": prior.scale.numpy(),
            "prior_presquash_loc": prior.presquash_loc.numpy(),
            "prior_presquash_scale": prior.presquash_scale.numpy(),
            "loc": out.loc.numpy(),
            "scale": out.scale.numpy(),
            "prior_share": out.prior_share.numpy(),
            "fallback": policy_broken and mode != "prior",
            "prior_invalid": prior_broken,
            "safe_stop": stop,
            "nonfinite_sensors": nonfinite,
            "reason": _reason(mode, policy_broken, prior_broken, stop, nonfinite),
            "prior_info": {name: value.numpy() for name, value in prior.info.items()},
        }
        return action.numpy(), info


def _reason(mode: str, policy_broken: bool, prior_broken: bool, stop: bool, nonfinite: list[str]) -> str | None:
    """One sentence for ``info["reason"]``: which expert was dropped and why (None when all was well)."""
    policy_down = policy_broken and mode != "prior"  # prior mode never reads the policy
    if not (policy_down or prior_broken or stop):
        return None
    parts = [f"non-finite sensors {nonfinite}"] if nonfinite else []
    if policy_down:
        parts.append("the policy's output is not finite")
    if prior_broken:
        parts.append("the prior is invalid (NaN/inf controller output or sensors)")
    if stop:
        outcome = "zero command (safe stop)"
    elif policy_down:
        outcome = "acted on the prior alone"
    elif mode == "bcf":
        outcome = "acted on the policy alone"
    else:
        outcome = "mode 'policy' does not need the prior"
    return "; ".join(parts) + f": {outcome}"


def load(
    checkpoint: str | Path,
    env_options: Mapping[str, Any] | None = None,
    seed: int | None = 0,
    single_thread: bool = True,
    compiled: bool = False,
    sigma_d: float | Sequence[float] | None = None,
    trusted: bool = False,
) -> DeployedBCF | DeployedBaseline:
    """Loads a trained agent for deployment, from a training checkpoint or a deploy file.

    Only the weights the deployed controller reads are loaded (all of them: a
    deploy file that lacks one is an error); the agent is rebuilt from the
    file's configuration, and told the frames trained (MCF's gate).

    Args:
        checkpoint: a ``checkpoint.pt`` written by training, or a deploy file
            written by :func:`export` (``recipes/export.py``).
        env_options: overrides of the checkpoint's ``env`` options (e.g. the
            deployment's ``velocity_cap`` or ``laser_range``); ``name`` cannot change.
        seed, single_thread: see :class:`~bcf_trl.deploy.base.Deployment`.
        compiled: BCF only, see :class:`DeployedBCF`.
        sigma_d: the prior's std floor at deployment (a scalar or one per action) instead of the
            checkpoint's; None keeps the checkpoint's. A smaller floor gives the prior more of the
            fused precision wherever the policy is not sure.
        trusted: also unpickle types beyond tensors and containers (a legacy file from a
            trusted source only: a file from elsewhere can run code this way). By default a
            file holding any other type is refused (:func:`bcf_trl.core.checkpoint.read_file`).

    Returns:
        A :class:`DeployedBCF` for ``algo=bcf`` (modes ``bcf``, ``policy``,
        ``prior``); a :class:`~bcf_trl.deploy.cheq.DeployedCHEQ` for ``algo=cheq``
        (its lambda carried between calls; ``reset()`` at an episode's start); a
        :class:`~bcf_trl.deploy.baselines.DeployedBaseline` for the other algorithms (modes ``policy``, the algorithm's deployed
        controller, and ``prior``).

    Raises:
        CheckpointError: the file is missing, unreadable or truncated, not a
            bcf_trl checkpoint or deploy file, holds a type outside the allow-list
            (unless ``trusted``), or its weights do not fit its configuration.
        ConfigError: a bad ``env_options`` field, ``compiled`` with another
            algorithm than BCF, or ``compiled`` and torch.compile failed.
    """
    state = load_checkpoint(checkpoint, trusted=trusted)
    # A checkpoint deploys as its deploy file: with the deployment its run resolved, not the fusion it explored with.
    cfg = deployed_config(state["config"], state.get("deployment"))
    env_cfg = dict(cfg.get("env") or {})
    if env_options:
        if not isinstance(env_options, Mapping):
            raise ConfigError(f"env_options: expected a mapping, got {type(env_options).__name__}")
        if "name" in env_options and env_options["name"] != env_cfg.get("name"):
            raise ConfigError(f"env_options.name: the checkpoint is for env={env_cfg.get('name')}, not {env_options['name']!r}")
        env_cfg.update(env_options)
    cfg["env"] = env_cfg
    cfg = with_deploy_sigma_d(cfg, sigma_d, field="sigma_d")
    validate_task(cfg)
    algorithm = get_algorithm(cfg["algo"]["name"])
    if compiled and algorithm.name != "bcf":
        raise ConfigError(f"compiled: only BCF's step is compiled; algo={algorithm.name} runs its collector policy eagerly")
    # One world, never stepped: only its specs and constants are used.
    env = make_env(env_cfg["name"], **{**{k: v for k, v in env_cfg.items() if k != "name"}, "batch_size": [1]})
    agent = make_agent(cfg, env)
    load_agent_weights(agent, state, checkpoint, optimiser=False)
    agent.tell_frames(int(state["frames"]))
    if algorithm.name == "bcf":
        return DeployedBCF.from_agent(agent, env, seed=seed, single_thread=single_thread, compiled=compiled)
    if algorithm.name == "cheq":  # its lambda is a state carried from step to step
        return DeployedCHEQ.from_agent(agent, env, seed=seed, single_thread=single_thread)
    return DeployedBaseline.from_agent(agent, env, seed=seed, single_thread=single_thread)


__all__ = ["DeployedBCF", "DeployedBaseline", "frame_sensors", "export", "load"]
