"""A trained BCF agent as a plain function for a robot's control loop: numpy in, numpy out.

>>> robot = load("runs/nav/bcf/.../checkpoint.pt")
>>> action, info = robot.act({"observation": obs, "laser": ranges, "goal_polar": goal})

What the caller passes. ``sensors`` maps names to arrays: ``"observation"``,
the policy input exactly as the task env builds it (19 values for ``nav``, 20
for ``panda``), plus every raw sensor the control prior reads, by the name of
its ``("sensors", name)`` entry in the env (e.g. ``laser`` and ``goal_polar``
for the navigation priors, ``qpos`` and ``goal_pos`` for the Panda priors;
``DeployedBCF.required`` lists them). The
observation is not rebuilt from the sensors: the robot's driver already
produces it for the policy, and rebuilding it here would duplicate the task's
normalisation. Other sensors of the task (e.g. ``qvel``) are accepted and
ignored; any other name, a missing name or a wrong shape is a ``ConfigError``.

Loading builds the task env once, unbatched and never stepped, for its specs
and for the constants the controller takes from it (laser geometry, joint
velocity limits, control period).

What ``act`` returns. ``tanh`` of the chosen pre-squash mean (no sampling):
``bcf`` the product of the policy's and the prior's Gaussians, ``policy`` the
ensemble's moment-matched Gaussian, ``prior`` the controller's own action on
the noiseless sensors. Whatever the mode, ``info`` carries every Gaussian for
logging, so the cost of a call does not depend on the mode beyond one extra
controller call in ``prior`` mode. A non-finite ensemble output falls back to
the prior (``fallback`` is then True); a non-finite controller output becomes
the zero command. The action is always finite and within [-1, 1].

Gradients are never tracked: ``act`` runs under ``torch.inference_mode``.

Monte-Carlo noise. With ``seed`` an integer (the default), the prior's sensor
noise is drawn from a generator re-seeded at every call, so ``act`` is a pure
function of its input: the same sensors give the same action, on the bench
and on the robot. ``seed=None`` draws fresh noise at every call.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase

from bcf_trl.agent import Agent, make_agent
from bcf_trl.checkpoint import load_checkpoint
from bcf_trl.compiled import CompiledBCFStep
from bcf_trl.config import validate_task
from bcf_trl.envs import make_env
from bcf_trl.exceptions import CheckpointError, ConfigError
from bcf_trl.policies import DEPLOY_MODES, BCFPolicy
from bcf_trl.priors.base import ControlPrior

OBSERVATION = "observation"


def _sensor_shapes(env: Any) -> dict[str, tuple[int, ...]]:
    """Shapes of the ``observation`` and of every ``("sensors", name)`` entry of an unbatched env."""
    spec = env.observation_spec
    shapes = {OBSERVATION: tuple(spec[OBSERVATION].shape)}
    if "sensors" in spec.keys():
        for name, leaf in spec["sensors"].items():
            shapes[name] = tuple(leaf.shape)
    return shapes


def frame_sensors(frame: TensorDictBase) -> dict[str, np.ndarray]:
    """``act``'s input from one unbatched frame of the task env: what a robot driver would pass.

    Args:
        frame: holds ``observation`` and the ``("sensors", name)`` entries.

    Returns:
        ``observation`` and every sensor by name, as numpy arrays (views, not copies).
    """
    sensors = {OBSERVATION: frame.get(OBSERVATION).numpy()}
    sensors.update({name: value.numpy() for name, value in frame.get("sensors").items()})
    return sensors


class DeployedBCF:
    """A BCF policy wrapped for a control loop: one observation in, one action out.

    Args:
        policy: a :class:`~bcf_trl.policies.BCFPolicy` (its trained weights).
        sensor_shapes: the accepted names and their shapes, ``observation`` included.
        seed: seed of the Monte-Carlo sensor noise, re-applied at every call
            (``act`` is then a pure function); ``None`` for fresh noise each call.
        single_thread: run ``act`` with one intra-op thread (the previous count
            is restored after the call). For one observation the kernels are too
            small to gain from threads, and on a loaded machine a parallel
            region waits for a descheduled thread: ``benchmarks/deploy_act.py``
            measured one thread 10x faster on a busy 2-core host.
        compiled: run the step as one ``torch.compile`` graph
            (:class:`~bcf_trl.compiled.CompiledBCFStep`): about half the
            latency on a small CPU, for 6-31 s of compilation here, once, and
            a C++ compiler on the machine. Values match the eager step to
            float32 rounding.

    Build one with :func:`load` (from a checkpoint), :meth:`from_agent` or :meth:`from_policy`.
    """

    def __init__(
        self,
        policy: BCFPolicy,
        sensor_shapes: Mapping[str, tuple[int, ...]],
        seed: int | None = 0,
        single_thread: bool = True,
        compiled: bool = False,
    ) -> None:
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
            raise ConfigError(f"seed: must be an integer >= 0 or None, got {seed!r}")
        if OBSERVATION not in sensor_shapes:
            raise ConfigError("sensor_shapes: must include 'observation'")
        prior: ControlPrior = policy.prior
        self._prior = prior
        self._policy = policy
        self._shapes = {name: tuple(shape) for name, shape in sensor_shapes.items()}
        # The controller's keys are ("sensors", name); it reads exactly these.
        self.required = [OBSERVATION] + [key[-1] if isinstance(key, tuple) else key for key in prior.in_keys]
        missing = [name for name in self.required if name not in self._shapes]
        if missing:
            raise ConfigError(f"sensor_shapes: the prior reads {missing}, which the task does not provide")
        self.action_dim = int(prior.controller.action_dim)
        self.seed = seed
        self.single_thread = bool(single_thread)
        self._generator = torch.Generator()
        if seed is None:
            self._generator.seed()
        self._step = CompiledBCFStep(policy, self._shapes) if compiled else None

    # ------------------------------------------------------------ builders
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
        batch = len(env.batch_size)
        shapes = {name: shape[batch:] for name, shape in _sensor_shapes(env).items()}
        return cls(policy, shapes, seed=seed, single_thread=single_thread, compiled=compiled)

    @classmethod
    def from_agent(
        cls, agent: Agent, env: Any, seed: int | None = 0, single_thread: bool = True, compiled: bool = False
    ) -> DeployedBCF:
        """Wraps an agent built by :func:`~bcf_trl.agent.make_agent` (trained or not); see :meth:`from_policy`."""
        return cls.from_policy(agent.policy, env, seed=seed, single_thread=single_thread, compiled=compiled)

    # ----------------------------------------------------------------- API
    @property
    def compiled(self) -> bool:
        """Whether ``act`` runs the ``torch.compile``d step."""
        return self._step is not None

    @property
    def sensor_names(self) -> list[str]:
        """Every name ``act`` accepts (``observation`` and the task's sensors)."""
        return list(self._shapes)

    def _tensors(self, sensors: Mapping[str, Any]) -> dict[str, torch.Tensor]:
        if not isinstance(sensors, Mapping):
            raise ConfigError(f"sensors: expected a mapping of name to array, got {type(sensors).__name__}")
        unknown = [name for name in sensors if name not in self._shapes]
        if unknown:
            raise ConfigError(f"sensors: unknown names {unknown}; this task's sensors are {self.sensor_names}")
        missing = [name for name in self.required if name not in sensors]
        if missing:
            raise ConfigError(f"sensors: missing {missing}; act() needs {self.required}")
        tensors = {}
        for name in self.required:
            try:
                array = np.asarray(sensors[name], dtype=np.float32)
            except (TypeError, ValueError) as err:
                raise ConfigError(f"sensors[{name!r}]: not a numeric array ({err})") from err
            if array.shape != self._shapes[name]:
                raise ConfigError(f"sensors[{name!r}]: expected shape {self._shapes[name]}, got {array.shape}")
            tensors[name] = torch.from_numpy(array)
        return tensors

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
            float32 ``[act]``; ``fallback`` (bool) and ``prior_info`` (the
            controller's diagnostics, e.g. an IK ``no_solution`` flag).

        Raises:
            ConfigError: an unknown mode, or a missing, unknown or misshapen sensor.
        """
        if mode not in DEPLOY_MODES:
            raise ConfigError(f"mode: expected one of {DEPLOY_MODES}, got {mode!r}")
        tensors = self._tensors(sensors)
        threads = torch.get_num_threads() if self.single_thread else 1
        if threads != 1:
            torch.set_num_threads(1)
        try:
            # inference_mode is no_grad without autograd's version bookkeeping:
            # about 25% less per-op overhead for these tiny kernels (deploy_act.py).
            with torch.inference_mode():
                return self._act(tensors, mode)
        finally:
            if threads != 1:
                torch.set_num_threads(threads)

    # ----------------------------------------------------------- internals
    def _act(self, tensors: dict[str, torch.Tensor], mode: str) -> tuple[np.ndarray, dict[str, Any]]:
        sensors = {name: tensors[name] for name in self.required[1:]}
        td = TensorDict({OBSERVATION: tensors[OBSERVATION], "sensors": sensors}, batch_size=[])
        if self.seed is not None:
            self._generator.manual_seed(self.seed)
        # One BCF pass computes every Gaussian reported in info. The tensor-level
        # call leaves a policy shared with a training run (from_agent) untouched:
        # its mode, its prior's generator and the tensordict's entries.
        if self._step is None:
            out = self._policy.gaussians(td, mode="bcf", generator=self._generator)
        else:
            noise = self._prior.sample_noise(td, self._generator)
            out = self._step(tensors[OBSERVATION], sensors, noise)
        ensemble, prior = out.ensemble, out.prior
        policy_broken = not ensemble.all_finite
        fallback = policy_broken
        if mode == "bcf":
            action = torch.tanh(out.loc)
        elif mode == "policy":
            # The policy's own mean, or the prior's where the ensemble broke (as BCFPolicy does).
            action = torch.tanh(out.loc if policy_broken else ensemble.policy_loc)
        else:
            action = self._prior.deterministic_action(td)
        if not bool(torch.isfinite(action).all()):
            # Only a broken controller gets here; the zero command is the safe stop.
            action = torch.zeros_like(action)
            fallback = True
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
            "fallback": fallback,
            "prior_info": {name: value.numpy() for name, value in prior.info.items()},
        }
        return action.numpy(), info


def load(
    checkpoint: str | Path,
    env_options: Mapping[str, Any] | None = None,
    seed: int | None = 0,
    single_thread: bool = True,
    compiled: bool = False,
) -> DeployedBCF:
    """Loads a training checkpoint for deployment.

    Args:
        checkpoint: a ``checkpoint.pt`` written by training.
        env_options: overrides of the checkpoint's ``env`` options (e.g. the
            deployment's ``velocity_cap`` or ``laser_range``); ``name`` cannot change.
        seed, single_thread, compiled: see :class:`DeployedBCF`.

    Returns:
        The deployment object.

    Raises:
        CheckpointError: the file is missing, unreadable or not a bcf_trl checkpoint.
        ConfigError: a bad ``env_options`` field, or ``compiled`` and torch.compile failed.
    """
    state = load_checkpoint(checkpoint)
    cfg = dict(state["config"])
    env_cfg = dict(cfg.get("env") or {})
    if env_options:
        if not isinstance(env_options, Mapping):
            raise ConfigError(f"env_options: expected a mapping, got {type(env_options).__name__}")
        if "name" in env_options and env_options["name"] != env_cfg.get("name"):
            raise ConfigError(f"env_options.name: the checkpoint is for env={env_cfg.get('name')}, not {env_options['name']!r}")
        env_cfg.update(env_options)
    cfg["env"] = env_cfg
    validate_task(cfg)
    # One world, never stepped: only its specs and constants are used.
    env = make_env(env_cfg["name"], **{**{k: v for k, v in env_cfg.items() if k != "name"}, "batch_size": [1]})
    agent = make_agent(cfg, env)
    try:
        agent.loss.load_state_dict(state["agent"]["loss"])
    except (KeyError, RuntimeError) as err:
        raise CheckpointError(f"agent: the checkpoint's weights do not fit its configuration ({err})") from err
    return DeployedBCF.from_agent(agent, env, seed=seed, single_thread=single_thread, compiled=compiled)


__all__ = ["DeployedBCF", "frame_sensors", "load"]
