"""Validation of a run configuration: every bad value is reported by its field name.

Nothing is clamped or corrected: a value out of its range is an error.
"""

from __future__ import annotations

import math
import numbers
import os
import re
from collections.abc import Mapping, Sequence
from typing import Any

import torch

from bcf_trl.algorithms import ALGORITHM_NAMES, get_algorithm
from bcf_trl.core.checkpoint import network_options
from bcf_trl.core.checks import checked_number
from bcf_trl.core.exceptions import ConfigError
from bcf_trl.envs import ENV_NAMES
from bcf_trl.modules.fusion import ACTION_SPREADS, FUSION_RULES, POLICY_SPREADS, SHARE_REDUCTIONS, check_share_gate
from bcf_trl.modules.policy import DEPLOY_MODES
from bcf_trl.objectives.schedules import StepSchedule
from bcf_trl.priors import PRIOR_NAMES
from bcf_trl.priors.space import PRIOR_SPACES

LOGGER_BACKENDS = ("csv", "tensorboard", "wandb", "none")
DEVICE_PATTERN = re.compile(r"auto|cpu|cuda(:\d+)?")


def resolve_device(value: Any, field: str = "device") -> torch.device:
    """The torch device of the ``device`` setting: ``auto`` (cuda when a GPU is present, else cpu), ``cpu``,
    ``cuda`` or ``cuda:N``. :func:`validate_training` checks only the spelling, so that a sweep for GPU
    nodes can be checked on a login node without one; this is called where the run starts.

    Raises:
        ConfigError: another value, or a CUDA device this machine does not have.
    """
    if not isinstance(value, str) or not DEVICE_PATTERN.fullmatch(value):
        raise ConfigError(f"{field}: expected auto, cpu, cuda or cuda:N, got {value!r}")
    if value == "auto":
        value = "cuda" if torch.cuda.is_available() else "cpu"
    device = torch.device(value)
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise ConfigError(f"{field}: {value!r} asked for, but torch finds no CUDA device on this machine (use cpu or auto)")
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise ConfigError(f"{field}: {value!r} asked for, but this machine has {torch.cuda.device_count()} CUDA device(s)")
        # With its index (cuda:0), so that config.yaml and eval.json name the card used.
        device = torch.device("cuda", device.index if device.index is not None else torch.cuda.current_device())
    return device


def available_cores() -> int:
    """The CPU cores this process may run on (its affinity: a SLURM job's or a container's share, not the machine's)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # a platform without sched_getaffinity (macOS)
        return os.cpu_count() or 1


def resolve_threads(value: Any, side_by_side: bool = False, field: str = "threads") -> int:
    """The torch intra-op thread count of the ``threads`` setting.

    Args:
        value: a positive integer, or ``auto``.
        side_by_side: the run is one of several jobs launched at once on this machine.

    Returns:
        ``value``; for ``auto``, 1 beside other jobs, else ``OMP_NUM_THREADS`` where it is set (the
        user's or the scheduler's choice, which torch itself follows), else :func:`available_cores`.

    Raises:
        ConfigError: neither ``auto`` nor an integer >= 1, or an ``OMP_NUM_THREADS`` that is not one.
    """
    if value == "auto":
        if side_by_side:
            return 1
        omp = os.environ.get("OMP_NUM_THREADS", "").strip()
        if omp:
            if not omp.isdigit() or int(omp) < 1:
                raise ConfigError(f"threads: auto reads OMP_NUM_THREADS, which must be an integer >= 1, got {omp!r}")
            return int(omp)
        return available_cores()
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise ConfigError(f"{field}: must be auto or an integer >= 1, got {value!r}")
    return int(value)


def _get(cfg: Mapping[str, Any], field: str) -> Any:
    node: Any = cfg
    for part in field.split("."):
        if not isinstance(node, Mapping) or part not in node:
            raise ConfigError(f"{field}: missing from the configuration")
        node = node[part]
    return node


def _integer(cfg, field: str, minimum: int) -> int:
    value = _get(cfg, field)
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ConfigError(f"{field}: must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _number(cfg, field: str, low: float, high: float = float("inf"), low_open: bool = True, high_open: bool = False) -> float:
    return checked_number(_get(cfg, field), field, low, high, low_open=low_open, high_open=high_open)


def _positive_values(cfg, field: str, allow_zero: bool) -> None:
    value = _get(cfg, field)
    values = list(value.values()) if isinstance(value, Mapping) else value
    values = values if isinstance(values, Sequence) and not isinstance(values, str) else [values]
    flat: list[Any] = []
    for v in values:
        flat.extend(v if isinstance(v, Sequence) and not isinstance(v, str) else [v])
    for v in flat:
        if isinstance(v, bool) or not isinstance(v, numbers.Real) or (v < 0 if allow_zero else v <= 0):
            bound = ">= 0" if allow_zero else "> 0"
            raise ConfigError(f"{field}: every value must be {bound}, got {value!r}")


def _choice(cfg, field: str, choices: Sequence[str]) -> str:
    value = _get(cfg, field)
    if value not in choices:
        raise ConfigError(f"{field}: unknown value {value!r}; choose one of {list(choices)}")
    return value


def validate_modes(modes: Sequence[str], field: str, allowed: Sequence[str] = DEPLOY_MODES, algo: str | None = None) -> None:
    """Checks a list of deploy modes against ``allowed`` (an algorithm's modes; all of BCF's by default)."""
    for mode in modes:
        if mode not in allowed:
            owner = f" of algo={algo}" if algo else ""
            raise ConfigError(f"{field}: unknown mode {mode!r}{owner}; choose from {list(allowed)}")


def trust_checkpoint(cfg: Mapping[str, Any]) -> bool:
    """``trust_checkpoint``: whether the run's checkpoint may unpickle any type (:func:`bcf_trl.core.checkpoint.read_file`)."""
    value = cfg.get("trust_checkpoint", False)
    if not isinstance(value, bool):
        raise ConfigError(f"trust_checkpoint: expected true or false, got {value!r}")
    return value


def validate_evaluation(cfg: Mapping[str, Any]) -> None:
    """Checks the fields of an evaluation run that training does not have."""
    trust_checkpoint(cfg)
    _integer(cfg, "episodes", 1)
    _integer(cfg, "seed", 0)
    if cfg.get("modes"):
        validate_modes(cfg["modes"], "modes")
    if cfg.get("deploy_sigma_d") is not None:
        _positive_values(cfg, "deploy_sigma_d", allow_zero=False)
    if cfg.get("deploy_fusion") is not None:
        _choice(cfg, "deploy_fusion", FUSION_RULES)
    if cfg.get("deploy_policy_spread") is not None:
        _choice(cfg, "deploy_policy_spread", POLICY_SPREADS)
    if cfg.get("deploy_share_reduce") is not None:
        _choice(cfg, "deploy_share_reduce", SHARE_REDUCTIONS)
    check_share_gate(cfg.get("deploy_share_gate"), "deploy_share_gate")


def validate_deployment(block: Any) -> None:
    """The ``deployment`` block of a training configuration (None: absent, as in files written before it)."""
    if block is None:
        return
    if not isinstance(block, Mapping):
        raise ConfigError(f"deployment: expected a mapping, got {block!r}")
    fusion = block.get("fusion")
    if fusion is not None and fusion not in FUSION_RULES:
        raise ConfigError(f"deployment.fusion: expected null or one of {list(FUSION_RULES)}, got {fusion!r}")
    reduce = block.get("share_reduce")
    if reduce is not None and reduce not in SHARE_REDUCTIONS:
        raise ConfigError(f"deployment.share_reduce: expected null or one of {list(SHARE_REDUCTIONS)}, got {reduce!r}")
    calibrated = False
    for key in ("ood_gate", "novelty_gate"):
        quantiles = check_share_gate(block.get(key), f"deployment.{key}")
        if quantiles is not None:
            if quantiles[1] > 1.0:
                raise ConfigError(f"deployment.{key}: quantiles must satisfy 0 <= q_low < q_high <= 1, got {list(quantiles)}")
            calibrated = True
    if block.get("novelty_gate") is not None and block.get("share_reduce") not in (None, "none"):
        raise ConfigError(f"deployment.novelty_gate: mixes per-dimension shares; share_reduce must be null or none, got {block.get('share_reduce')!r}")
    if calibrated:
        for field, low in (("calibration_episodes", 1), ("calibration_seed", 0)):
            value = block.get(field)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ConfigError(f"deployment.{field}: expected an integer >= {low}, got {value!r}")


def deployed_config(cfg: Mapping[str, Any], deployment: Mapping[str, Any] | None) -> dict[str, Any]:
    """``cfg`` as its BCF deploys: ``fusion``, ``share_reduce``, ``ood_gate`` and ``novelty`` (the detector's record:
    reference observations and gate) from the deployment that training resolved
    (``bcf_trl.trainers.calibration.calibrate_deployment``, kept in the checkpoint), and its summary under
    ``deployment.resolved``; None (no deployment, or a file written before there was one): ``cfg`` as it is."""
    if not deployment:
        return dict(cfg)
    out = dict(cfg)
    for key in ("fusion", "share_reduce", "ood_gate", "novelty"):
        if deployment.get(key) is not None:
            out[key] = deployment[key]
    out["deployment"] = {**(cfg.get("deployment") or {}), "resolved": deployment_summary(deployment)}
    return out


def deployment_summary(deployment: Mapping[str, Any]) -> dict[str, Any]:
    """A resolved deployment without its tensors (for eval.json and the record): the novelty detector's
    reference set becomes its shape and gate."""
    out = dict(deployment)
    novelty = out.get("novelty")
    if novelty is not None:
        out["novelty"] = {"gate": list(novelty["gate"]), "reference_states": int(novelty["reference"].shape[0]),
                          "features": int(novelty["reference"].shape[1])}
    return out


def with_deploy_fusion(
    cfg: Mapping[str, Any], rule: str | None, spread: str | None = None, reduce: str | None = None, gate: Any = None
) -> dict[str, Any]:
    """``cfg`` with the fusion rule, the policy's spread, the share's reduction and its gate replaced (None: unchanged).

    Like the floor, neither is a weight: the same networks deploy under any of them.
    """
    out = dict(cfg)
    if rule is not None:
        if rule not in FUSION_RULES:
            raise ConfigError(f"deploy_fusion: unknown value {rule!r}; choose one of {list(FUSION_RULES)}")
        out["fusion"] = rule
    if spread is not None:
        if spread not in POLICY_SPREADS:
            raise ConfigError(f"deploy_policy_spread: unknown value {spread!r}; choose one of {list(POLICY_SPREADS)}")
        out["policy_spread"] = spread
    if reduce is not None:
        if reduce not in SHARE_REDUCTIONS:
            raise ConfigError(f"deploy_share_reduce: unknown value {reduce!r}; choose one of {list(SHARE_REDUCTIONS)}")
        out["share_reduce"] = reduce
    if gate is not None:
        out["share_gate"] = list(check_share_gate(gate, "deploy_share_gate"))
    return out


def with_deploy_sigma_d(cfg: Mapping[str, Any], sigma_d: Any, field: str = "deploy_sigma_d") -> dict[str, Any]:
    """``cfg`` with the prior's std floor replaced by ``sigma_d`` (None: unchanged), checked like the training
    field; an error names ``field`` (the caller's name for the value).

    The floor is not a weight: a deployment may choose its own (a smaller one trusts the prior more off the
    training data, a larger one the policy), and the networks are the same.
    """
    if sigma_d is None:
        return dict(cfg)
    sigma_d = list(sigma_d) if isinstance(sigma_d, Sequence) and not isinstance(sigma_d, str) else sigma_d
    _positive_values({field: sigma_d}, field, allow_zero=False)
    return {**cfg, "sigma_d": sigma_d, "prior": {**cfg["prior"], "sigma_d": sigma_d}}


def validate_task(cfg: Mapping[str, Any]) -> None:
    """Checks the env / prior / fusion fields (what evaluation needs)."""
    env_name = _choice(cfg, "env.name", ENV_NAMES)
    _choice(cfg, "algo.name", ALGORITHM_NAMES)
    prior_name = _choice(cfg, "prior.name", sorted(PRIOR_NAMES))
    if PRIOR_NAMES[prior_name] != env_name:
        raise ConfigError(f"prior.name: {prior_name!r} is a prior for env={PRIOR_NAMES[prior_name]}, not env={env_name}")
    _positive_values(cfg, "sigma_d", allow_zero=False)
    _positive_values(cfg, "sigma_model", allow_zero=True)
    _integer(cfg, "mc_samples", 1)
    _choice(cfg, "prior_space", PRIOR_SPACES)
    if "fusion" in cfg:
        _choice(cfg, "fusion", FUSION_RULES)
    if "policy_spread" in cfg:
        _choice(cfg, "policy_spread", POLICY_SPREADS)
    if "share_reduce" in cfg:
        _choice(cfg, "share_reduce", SHARE_REDUCTIONS)
    if check_share_gate(cfg.get("share_gate")) is not None and cfg.get("policy_spread", "mixture") not in ACTION_SPREADS:
        raise ConfigError(
            f"share_gate: gates a spread in action units; policy_spread must be one of {list(ACTION_SPREADS)}, "
            f"got {cfg.get('policy_spread', 'mixture')!r}"
        )
    check_share_gate(cfg.get("ood_gate"), "ood_gate")
    validate_deployment(cfg.get("deployment"))
    if check_share_gate(cfg.get("share_gate")) is not None and cfg.get("share_reduce") in ("pooled", "task"):
        raise ConfigError(
            f"share_reduce: {cfg['share_reduce']!r} reads the experts' variances, which a share_gate replaces; use none or max"
        )
    _integer(cfg, "members", 1)
    for field in ("network.actor_hidden", "network.critic_hidden"):
        hidden = _get(cfg, field)
        if not isinstance(hidden, Sequence) or not hidden or any(isinstance(h, bool) or not isinstance(h, int) or h < 1 for h in hidden):
            raise ConfigError(f"{field}: must be a non-empty list of positive integers, got {hidden!r}")
    if _get(cfg, "network.prior_fn_scale") is not None:
        _number(cfg, "network.prior_fn_scale", 0.0)
    # Configurations written before the option existed leave it out (network_options fills it in).
    layer_norm = network_options(cfg)["critic_layer_norm"]
    if not isinstance(layer_norm, bool):
        raise ConfigError(f"network.critic_layer_norm: must be true or false, got {layer_norm!r}")


def validate_training(cfg: Mapping[str, Any]) -> None:
    """Checks every field a training run reads."""
    validate_task(cfg)
    algorithm = get_algorithm(_get(cfg, "algo.name"))
    if not algorithm.trainable:
        raise ConfigError(f"algo.name: {algorithm.name!r} has nothing to train; use recipes/evaluate.py algo={algorithm.name}")
    _integer(cfg, "seed", 0)
    resolve_threads(_get(cfg, "threads"))
    device = cfg.get("device", "auto")
    if not isinstance(device, str) or not DEVICE_PATTERN.fullmatch(device):
        raise ConfigError(f"device: expected auto, cpu, cuda or cuda:N, got {device!r}")
    buffer_device = cfg["buffer"].get("device")
    if buffer_device is not None and (not isinstance(buffer_device, str) or buffer_device == "auto" or not DEVICE_PATTERN.fullmatch(buffer_device)):
        raise ConfigError(f"buffer.device: expected null, cpu, cuda or cuda:N, got {buffer_device!r}")
    if not isinstance(cfg.get("skip_finished", False), bool):
        raise ConfigError(f"skip_finished: expected true or false, got {cfg['skip_finished']!r}")
    trust_checkpoint(cfg)
    batch = _integer(cfg, "optim.batch_size", 1)
    _number(cfg, "optim.utd", 0.0)
    _number(cfg, "optim.lr", 0.0)
    _number(cfg, "optim.gamma", 0.0, 1.0)
    _number(cfg, "optim.polyak", 0.0, 1.0, low_open=False, high_open=True)
    _number(cfg, "optim.alpha_init", 0.0)
    if not isinstance(cfg["optim"].get("fixed_alpha", False), bool):
        raise ConfigError(f"optim.fixed_alpha: expected true or false, got {cfg['optim']['fixed_alpha']!r}")
    if not isinstance(cfg["optim"].get("loop_critics", False), bool):
        raise ConfigError(f"optim.loop_critics: expected true or false, got {cfg['optim']['loop_critics']!r}")
    if _get(cfg, "optim.target_entropy") is not None:
        _number(cfg, "optim.target_entropy", float("-inf"), low_open=True)
    _integer(cfg, "optim.n_steps", 1)
    _number(cfg, "optim.bc_weight", 0.0, low_open=False)
    schedule = StepSchedule.from_config(_get(cfg, "optim.bc_weight"), cfg["optim"].get("bc_schedule"), "optim.bc_schedule", "optim.bc_weight")
    _integer(cfg, "optim.warmup_frames", 0)
    _integer(cfg, "optim.random_frames", 0)
    _choice(cfg, "optim.loss_function", ("l2", "smooth_l1", "l1"))
    if "precision" in cfg["optim"]:
        _choice(cfg, "optim.precision", ("fp32", "bf16"))
    if not isinstance(cfg["optim"].get("compile", False), bool):
        raise ConfigError(f"optim.compile: expected true or false, got {cfg['optim']['compile']!r}")
    if not isinstance(cfg["optim"].get("cudagraphs", False), bool):
        raise ConfigError(f"optim.cudagraphs: expected true or false, got {cfg['optim']['cudagraphs']!r}")
    size = _integer(cfg, "buffer.size", 1)
    if size < batch:
        raise ConfigError(f"buffer.size: must be >= optim.batch_size ({batch}), got {size}")
    _integer(cfg, "collector.total_frames", 1)
    per_batch = _integer(cfg, "collector.frames_per_batch", 1)
    env_batch = _integer(cfg, "collector.env_batch", 1)
    if per_batch % env_batch:
        raise ConfigError(f"collector.frames_per_batch: must be a multiple of collector.env_batch ({env_batch}), got {per_batch}")
    workers = _integer(cfg, "collector.workers", 1)
    if workers > 1 and str(device) != "cpu" and (device != "auto" or torch.cuda.is_available()):
        raise ConfigError(f"collector.workers: {workers} worker processes need device=cpu (they act with CPU copies of the policy), got device={device}")
    env = _get(cfg, "env")
    switch = [f"env.{key}" for key in ("switch_arena_at_frames", "switch_arena_file") if env.get(key) is not None]
    if switch and env["name"] != "nav":
        raise ConfigError(f"{switch[0]}: only env=nav has arenas to switch, not env={env['name']}")
    if switch and workers > 1:
        raise ConfigError(f"{switch[0]}: needs collector.workers=1 (worker processes build their own envs, which the trainer cannot switch)")
    snapshots = cfg.get("snapshot_at_frames") or []
    if not isinstance(snapshots, (list, tuple)) or not all(isinstance(n, int) and not isinstance(n, bool) for n in snapshots):
        raise ConfigError(f"snapshot_at_frames: expected a list of frame counts, got {snapshots!r}")
    for start, _ in schedule.steps:
        if start >= cfg["collector"]["total_frames"]:
            raise ConfigError(
                f"optim.bc_schedule: the step at {start} frames is not before collector.total_frames ({cfg['collector']['total_frames']}); it would never apply"
            )
    for n in snapshots:
        if not 1 <= n <= cfg["collector"]["total_frames"]:
            raise ConfigError(f"snapshot_at_frames: {n} is outside 1..collector.total_frames ({cfg['collector']['total_frames']}); it would never be written")
    for field in ("checkpoint_every", "eval.every_frames", "logger.every_frames"):
        every = _integer(cfg, field, 1)
        if every % per_batch:
            raise ConfigError(f"{field}: must be a multiple of collector.frames_per_batch ({per_batch}), got {every}")
    _integer(cfg, "eval.episodes", 1)
    validate_modes(_get(cfg, "eval.modes"), "eval.modes", algorithm.modes, algorithm.name)
    _choice(cfg, "logger.backend", LOGGER_BACKENDS)
