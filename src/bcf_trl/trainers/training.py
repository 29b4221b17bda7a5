"""The training loop the recipes call: collector -> replay buffer -> ensemble SAC updates.

Determinism and resume: training is cut into segments of ``checkpoint_every``
frames. Each segment starts by seeding the collector's env with
``seed + segment`` and resetting it, and each checkpoint is written at a
segment boundary with every RNG state (CUDA's too when the run is on a GPU).
A run resumed from a boundary checkpoint therefore replays exactly what the
uninterrupted run does: same transitions, same minibatches, same parameters
(on the same device). A checkpoint written
on SIGINT / SIGTERM mid-segment resumes correctly too, but starts a new
segment early, so it is not bit-identical to an uninterrupted run.

Arena switch (``env.switch_arena_at_frames``, ``env.switch_arena_file``, nav
only): after the first collected batch that brings the frame count to the
switch frame or past it, the training env and the evaluation env draw their
episodes from the new arenas (``NavigationEnv.set_arenas``), and the collector
is reset so that every world starts its next episode there; the episodes under
way are cut as at a segment start. The evaluation at that frame count is the
first one on the new arenas. A resumed run whose checkpoint lies past the switch
applies it before collecting, so it matches the uninterrupted run.

Devices (``device``): the networks, the loss (target networks included), the
optimiser's state, the replay buffer's storage (``buffer.device``) and the
sampled batches live on the run's device; the MuJoCo envs and the priors' numpy
parts stay on the CPU, and the collector moves each step between the two
(``policy_device`` / ``env_device``). The agent is built on the CPU and then
moved, so a run's initial weights are the same on every device.
"""

from __future__ import annotations

import functools
import json
import logging
import math
import random
import signal
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.data import LazyMemmapStorage, LazyTensorStorage, ReplayBuffer
from torchrl.envs import EnvBase, TransformedEnv
from torchrl.envs.utils import ExplorationType
from torchrl.record.loggers import get_logger
from tqdm import tqdm

from bcf_trl.algorithms.agent import TRANSITION_KEYS, Agent, make_agent
from bcf_trl.config.task_env import make_task_env
from bcf_trl.config.validate import DEVICE_PATTERN, deployment_summary, resolve_device, resolve_threads, trust_checkpoint, validate_training
from bcf_trl.core.checkpoint import load_agent_weights, load_checkpoint, save_checkpoint
from bcf_trl.core.exceptions import CheckpointError, ConfigError
from bcf_trl.deploy.deploy_file import agent_deploy_state, write_deploy_file
from bcf_trl.modules.novelty import ObservationNovelty
from bcf_trl.objectives.losses import EnsembleSACLoss
from bcf_trl.objectives.returns import n_step_transitions
from bcf_trl.objectives.schedules import StepSchedule
from bcf_trl.objectives.update import UpdateStep
from bcf_trl.trainers.calibration import calibrate_deployment
from bcf_trl.trainers.diagnostics import critic_diagnostics
from bcf_trl.trainers.evaluation import evaluate_modes, format_table
from bcf_trl.trainers.metrics_log import MetricsCSV
from bcf_trl.trainers.plotting import plot_learning_curve

log = logging.getLogger(__name__)

__all__ = ["TRANSITION_KEYS", "Trainer", "make_replay_buffer", "make_training_env"]


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def rng_states(device: torch.device | None = None) -> dict[str, Any]:
    """Every generator a run draws from: torch's CPU one, numpy's, Python's, and CUDA's on a CUDA ``device``."""
    states = {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}
    if device is not None and device.type == "cuda":
        states["cuda"] = torch.cuda.get_rng_state_all()
    return states


def set_rng_states(states: Mapping[str, Any]) -> None:
    torch.set_rng_state(states["torch"])
    np.random.set_state(states["numpy"])
    random.setstate(states["python"])
    if "cuda" in states:
        if len(states["cuda"]) > torch.cuda.device_count():
            raise CheckpointError(f"checkpoint: saved on {len(states['cuda'])} CUDA device(s), this machine has {torch.cuda.device_count()}")
        torch.cuda.set_rng_state_all(states["cuda"])


def make_training_env(cfg: Mapping[str, Any], batch: int, env_transform=None) -> EnvBase:
    """The task env the collector steps: :func:`make_task_env`, with the agent's transform if it has one."""
    env = make_task_env(cfg, batch)
    return env if env_transform is None else TransformedEnv(env, env_transform())


def storage_device(cfg: Mapping[str, Any], device: torch.device) -> torch.device:
    """Where the replay buffer's rows live: ``buffer.device`` (null: the run's ``device``); a
    memory-mapped buffer (``buffer.memmap``) is a file, so on the CPU.

    Raises:
        ConfigError: a ``buffer.device`` that is not cpu, null or the run's device.
    """
    wanted = cfg["buffer"].get("device")
    if wanted is not None and (not isinstance(wanted, str) or wanted == "auto" or not DEVICE_PATTERN.fullmatch(wanted)):
        raise ConfigError(f"buffer.device: expected null, cpu, cuda or cuda:N, got {wanted!r}")
    if cfg["buffer"]["memmap"]:
        if wanted not in (None, "cpu"):
            raise ConfigError(f"buffer.device: a memory-mapped buffer (buffer.memmap=true) is on the CPU, got {wanted!r}")
        return torch.device("cpu")
    if wanted is None:
        return device
    if wanted == "cpu":
        return torch.device("cpu")
    if resolve_device(wanted, "buffer.device") != device:
        raise ConfigError(f"buffer.device: expected null, cpu or the run's device ({device}), got {wanted!r}")
    return device


def make_replay_buffer(cfg: Mapping[str, Any], run_dir: Path, device: torch.device | str = "cpu") -> ReplayBuffer:
    """A uniform replay buffer on :func:`storage_device`; memory-mapped on disk when ``buffer.memmap``.

    Rows held on the CPU for a CUDA run are sampled into pinned memory, so that the
    copy of each batch to the GPU does not block (``Trainer._update``).
    """
    size = cfg["buffer"]["size"]
    device = torch.device(device)
    where = storage_device(cfg, device)
    if cfg["buffer"]["memmap"]:
        storage = LazyMemmapStorage(size, scratch_dir=str(run_dir / "buffer"))
    else:
        storage = LazyTensorStorage(size, device=where)
    return ReplayBuffer(storage=storage, pin_memory=where.type == "cpu" and device.type == "cuda")


def buffer_checkpoint(buffer: ReplayBuffer) -> dict[str, Any]:
    """The buffer's filled rows and its bookkeeping, without the unwritten capacity.

    ``ReplayBuffer.state_dict()`` holds the whole pre-allocated storage
    (hundreds of MB for a 1e6 buffer); only the rows written so far matter.
    """
    state = buffer.state_dict()
    filled = len(buffer.storage)
    state.pop("_storage")
    return {"rows": buffer.storage[:filled].clone() if filled else None, "state": state}


def restore_buffer(buffer: ReplayBuffer, saved: Mapping[str, Any]) -> None:
    """Refills an empty buffer from :func:`buffer_checkpoint` (same rows, same write cursor)."""
    if saved["rows"] is None:
        return
    buffer.extend(saved["rows"])
    state = buffer.state_dict()
    state.update(saved["state"])
    buffer.load_state_dict(state)


class Trainer:
    """Trains the algorithm of ``cfg.algo`` as configured by ``cfg`` into ``run_dir``.

    Args:
        cfg: the run configuration, a plain nested mapping (validated here).
        run_dir: the run folder; holds config.yaml, metrics.csv,
            learning_curve.png, checkpoint.pt and eval.json.
    """

    def __init__(self, cfg: Mapping[str, Any], run_dir: str | Path) -> None:
        validate_training(cfg)
        self.cfg = cfg
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.checkpoint_path = self.run_dir / "checkpoint.pt"
        self.seed = int(cfg["seed"])
        self.device = resolve_device(cfg.get("device", "auto"))
        self.threads = resolve_threads(cfg["threads"])
        torch.set_num_threads(self.threads)
        seed_everything(self.seed)
        collector_cfg = cfg["collector"]
        self.train_env = make_task_env(cfg, collector_cfg["env_batch"])
        self.eval_env = make_task_env(cfg, cfg["eval"]["episodes"])
        task_env = self.train_env  # the env itself, before the agent's transform wraps it
        self.agent: Agent = make_agent(cfg, self.train_env).to(self.device)
        agent = self.agent
        if agent.env_transform is not None:
            self.train_env = TransformedEnv(self.train_env, agent.env_transform())
        self.update_step = UpdateStep.from_config(cfg["optim"], agent.loss, agent.optimiser, agent.target_updater)
        self.bc_schedule = StepSchedule.from_config(cfg["optim"]["bc_weight"], cfg["optim"].get("bc_schedule"), "optim.bc_schedule", "optim.bc_weight")
        if self.bc_schedule.steps and not isinstance(agent.loss, EnsembleSACLoss):
            raise ConfigError(f"optim.bc_schedule: algo={cfg['algo']['name']}'s loss has no behaviour term to schedule")
        if self.bc_schedule.steps and self.update_step.cudagraphs:
            # The recorded graph holds the behaviour weight it was captured with.
            raise ConfigError("optim.bc_schedule: cannot change the behaviour weight under optim.cudagraphs=true; set one of them")
        self.buffer = make_replay_buffer(cfg, self.run_dir, self.device)
        self.frames = 0
        self.updates = 0
        self.last_checkpoint_frames = -1
        self.total_frames = int(collector_cfg["total_frames"])
        self.frames_per_batch = int(collector_cfg["frames_per_batch"])
        self.n_steps = int(cfg["optim"]["n_steps"])
        # TD0 discounts the bootstrap by gamma ** steps_to_next_obs when the transition holds it.
        self.n_step_keys = ("steps_to_next_obs",) if self.n_steps > 1 else ()
        self._stop_requested = False
        self._resume_rng: dict[str, Any] | None = None
        self._diagnostics: dict[str, float] = {}
        if cfg.get("resume", False):
            self._restore()
        # The env has checked the switch options (and that the arenas load).
        self.switch_arena_at_frames: int | None = getattr(task_env, "switch_arena_at_frames", None)
        self._switch_envs = (task_env, self.eval_env)
        self.arenas_switched = False
        if self._switch_due():  # resumed past the switch: collect where the uninterrupted run does
            self._switch_arenas()
        # Deploy files of the policy at chosen frames (snapshots/frames_<n>.pt); a resumed run wrote those before its checkpoint.
        self.pending_snapshots = sorted(n for n in cfg.get("snapshot_at_frames") or [] if n > self.frames)
        self.metrics = MetricsCSV(self.run_dir / "metrics.csv", truncate_after=self.frames if cfg.get("resume") else None)
        self.logger = self._make_logger()
        self.collector = self._make_collector()

    # ----------------------------------------------------------------- wiring
    def _make_collector(self):
        workers = self.cfg["collector"]["workers"]
        common = dict(
            frames_per_batch=self.frames_per_batch,
            total_frames=-1,
            exploration_type=ExplorationType.RANDOM,
            auto_register_policy_transforms=False,
            # The MuJoCo envs step on the CPU; the policy acts on the run's device, and the
            # collected batch arrives there (the n-step targets and the buffer's rows are computed on it).
            env_device="cpu",
            policy_device=self.device,
            storing_device=self.device,
        )
        if workers > 1:
            # A partial of plain data: a closure over self would ship the whole trainer to each worker.
            batch, transform = self.cfg["collector"]["env_batch"], self.agent.env_transform
            env_fns = [functools.partial(make_training_env, self.cfg, batch, transform) for _ in range(workers)]
            return MultiSyncCollector(env_fns, self.agent.policy, **common)
        return Collector(self.train_env, self.agent.policy, **common)

    def _make_logger(self):
        backend = self.cfg["logger"]["backend"]
        if backend == "none":
            return None
        return get_logger(backend, logger_name=str(self.run_dir / "logs"), experiment_name=self.cfg["logger"].get("experiment") or "bcf")

    def _start_segment(self) -> None:
        """Seeds and resets the collector's envs: the start of a reproducible segment."""
        if self._resume_rng is not None:
            set_rng_states(self._resume_rng)
            self._resume_rng = None
        segment = self.frames // self.cfg["checkpoint_every"]
        self.collector.set_seed(self.seed + 1 + segment)
        self.collector.reset()

    def _switch_due(self) -> bool:
        return self.switch_arena_at_frames is not None and not self.arenas_switched and self.frames >= self.switch_arena_at_frames

    def _switch_arenas(self) -> None:
        """Training and evaluation episodes from now on are drawn from ``env.switch_arena_file``."""
        for env in self._switch_envs:
            env.set_arenas(env.switch_arena_file)
        self.arenas_switched = True

    # ------------------------------------------------------------ checkpoints
    def _write_due_snapshots(self) -> None:
        """The policy's deploy file for every snapshot frame the batch just collected has reached.

        It holds the weights after that batch's updates; its ``frames`` is the
        frame count reached (the first batch at or past the requested frame).
        """
        while self.pending_snapshots and self.frames >= self.pending_snapshots[0]:
            requested = self.pending_snapshots.pop(0)
            state = agent_deploy_state(self.agent, self.cfg, self.frames, self.updates, self.run_dir)
            write_deploy_file(state, self.run_dir / "snapshots" / f"frames_{requested}.pt")

    def _checkpoint(self) -> None:
        save_checkpoint(
            self.checkpoint_path,
            {
                "config": self.cfg,
                "env_name": self.cfg["env"]["name"],
                "frames": self.frames,
                "updates": self.updates,
                "agent": self.agent.state_dict(),
                "buffer": buffer_checkpoint(self.buffer),
                "rng": rng_states(self.device),
                # How the finished run deploys (finish()); a resumed run resolves it again when it finishes.
                **({"deployment": self.deployment} if getattr(self, "deployment", None) is not None else {}),
            },
        )
        self.last_checkpoint_frames = self.frames

    def _restore(self) -> None:
        state = load_checkpoint(
            self.checkpoint_path, expect_env=self.cfg["env"]["name"], expect_config=self.cfg, trusted=trust_checkpoint(self.cfg)
        )
        load_agent_weights(self.agent, state, self.checkpoint_path)
        try:
            restore_buffer(self.buffer, state["buffer"])
            self.frames = int(state["frames"])
            self.updates = int(state["updates"])
            missing = [name for name in ("torch", "numpy", "python") if name not in state["rng"]]
        except (KeyError, TypeError, ValueError, RuntimeError) as err:
            raise CheckpointError(
                f"checkpoint: {str(self.checkpoint_path)!r} cannot be resumed ({type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''})"
            ) from err
        if missing:
            raise CheckpointError(f"checkpoint: {str(self.checkpoint_path)!r} cannot be resumed (no RNG states {missing})")
        self.last_checkpoint_frames = self.frames
        # Applied when training starts: building the collector draws random numbers.
        self._resume_rng = state["rng"]

    # --------------------------------------------------------------- training
    def _update(self, count: int) -> dict[str, float]:
        """``count`` gradient steps; returns the losses averaged over them and the last step's statistics.

        The loss's ``loss_*`` entries are summed and minimised (``UpdateStep``); its
        other entries except ``member_*`` (e.g. ``alpha``, ``entropy``, ``beta``)
        are logged as their mean over members, ``<name>_mean``.
        """
        members, batch = self.agent.members, self.cfg["optim"]["batch_size"]
        outs = []
        on_device = storage_device(self.cfg, self.device) == self.device
        for _ in range(count):
            sample = self.buffer.sample(members * batch).reshape(members, batch)
            if not on_device:  # CPU rows of a CUDA run: pinned by the buffer, copied without blocking
                sample = sample.to(self.device, non_blocking=True)
            out = self.update_step.step(sample)
            # A CUDA graph's outputs are its static buffers, overwritten by the next replay.
            outs.append(out.clone() if self.update_step.cudagraphs else out)
            self.updates += 1
        # One conversion to Python numbers per call, not one per update and entry.
        last = outs[-1]
        totals = {key: float(torch.stack([out[key] for out in outs]).mean()) for key in last.keys() if key.startswith("loss_")}
        for key in last.keys():
            if not key.startswith(("loss_", "member_")):
                totals[f"{key}_mean"] = float(last[key].float().mean())
        return totals

    def _record_batch(self, data: TensorDictBase) -> None:
        """Accumulates the agent's diagnostics (only the entries its policy declares) and the task's counts."""
        d = self._diagnostics
        d["frames"] = d.get("frames", 0) + data.numel()
        for key, (name, reduction) in self.agent.diagnostics.items():
            value = data.get(key)
            if reduction == "mean":
                d[name] = d.get(name, 0.0) + float(value.float().reshape(data.numel(), -1).mean(-1).sum())
            else:
                d[name] = d.get(name, 0) + int(value.sum())
        for flag in ("prior_invalid", "safe_stop"):  # faults the policy survived, counted not hidden
            if flag in data.keys():
                d[flag] = d.get(flag, 0) + int(data[flag].sum())
        d["reward"] = d.get("reward", 0.0) + float(data["next", "reward"].sum())
        d["episodes"] = d.get("episodes", 0) + int(data["next", "done"].sum())
        for flag in ("collision", "joint_limit"):
            if ("next", flag) in data.keys(True):
                d[flag + "s"] = d.get(flag + "s", 0) + int(data["next", flag].sum())

    def _flush_diagnostics(self) -> dict[str, float]:
        d, self._diagnostics = self._diagnostics, {}
        frames = max(d.get("frames", 0), 1)
        row = {}
        for name, reduction in self.agent.diagnostics.values():
            row[f"train/{name}"] = d.get(name, 0.0) / frames if reduction == "mean" else d.get(name, 0)
        row.update({
            "train/reward_per_step": d.get("reward", 0.0) / frames,
            "train/episodes": d.get("episodes", 0),
        })
        if self.switch_arena_at_frames is not None:
            row["train/arena_switched"] = int(self.arenas_switched)  # 1 from the switch frame on
        for flag, name in (("prior_invalid", "prior_invalid"), ("safe_stop", "safe_stops"), ("collisions", "collisions"), ("joint_limits", "joint_limits")):
            if flag in d:
                row["train/" + name] = d[flag]
        return row

    def evaluate(self, keep_rollouts: bool = False):
        self.agent.tell_frames(self.frames)
        return evaluate_modes(self.eval_env, self.agent.policy, self.cfg["eval"]["modes"], seed=self.cfg["eval"]["seed"], keep_rollouts=keep_rollouts)

    def _evaluate_and_log(self) -> dict[str, dict[str, Any]]:
        # The final evaluation's rollouts feed the deployment figures.
        final = self.frames >= self.total_frames
        diagnose = bool(self.cfg["eval"].get("critic_diagnostics", False))
        if diagnose and not self.agent.critic_diagnostics:
            # The diagnostics evaluate the critics on the bare observation; these read more (CHEQ's lambda).
            if not getattr(self, "_told_no_diagnostics", False):
                log.warning("eval.critic_diagnostics: algo=%s's critics read more than the observation; the diagnostics are skipped", self.cfg["algo"]["name"])
                self._told_no_diagnostics = True
            diagnose = False
        summaries, rollouts = self.evaluate(keep_rollouts=diagnose or (final and self.cfg.get("plot", True)))
        row = {f"eval/{mode}/{k}": v for mode, s in summaries.items() for k, v in s.items() if isinstance(v, (int, float))}
        if diagnose:
            for mode, rollout in rollouts.items():
                stats = critic_diagnostics(self.agent.loss, self.agent.policy.ensemble_actor, rollout.to(self.device), self.cfg["optim"]["gamma"])
                row.update({f"diag/{mode}/{k}": v for k, v in stats.items()})
        if not (final and self.cfg.get("plot", True)):
            rollouts = {}
        self._log(row)
        self._last_eval = (self.frames, summaries, rollouts)
        return summaries

    def _log(self, row: Mapping[str, Any]) -> None:
        self.metrics.write({"frames": self.frames, "updates": self.updates, **row})
        if self.logger is not None:
            for key, value in row.items():
                if isinstance(value, (int, float)) and value is not None and math.isfinite(value):
                    self.logger.log_scalar(key, value, step=self.frames)

    def _request_stop(self, signum, frame) -> None:  # noqa: ARG002 - signal handler signature
        self._stop_requested = True

    def train(self) -> dict[str, Any]:
        """Runs to ``collector.total_frames``, evaluates, writes the run folder; returns eval.json's content."""
        cfg = self.cfg
        previous_handlers = {sig: signal.signal(sig, self._request_stop) for sig in (signal.SIGINT, signal.SIGTERM)}
        warmup = cfg["optim"]["warmup_frames"]
        utd = cfg["optim"]["utd"]
        update_credit = 0.0
        started = time.perf_counter()
        start_frames = self.frames
        try:
            self._start_segment()
            iterator = iter(self.collector)
            bar = tqdm(total=self.total_frames, initial=self.frames, desc="frames", dynamic_ncols=True, disable=not cfg.get("progress", True))
            while self.frames < self.total_frames and not self._stop_requested:
                self.agent.tell_frames(self.frames)
                data = next(iterator)
                flat = data.reshape(-1)
                transitions = n_step_transitions(data, cfg["optim"]["gamma"], self.n_steps)
                self.buffer.extend(self.agent.transition(transitions.reshape(-1), extra_keys=self.n_step_keys))
                self.frames += flat.numel()
                bar.update(flat.numel())
                self._record_batch(flat)
                if self._switch_due():
                    self._switch_arenas()
                    self.collector.reset()  # every world's next episode is in the new arenas
                losses: dict[str, float] = {}
                if self.frames >= warmup and len(self.buffer) >= cfg["optim"]["batch_size"]:
                    update_credit += utd * flat.numel()
                    count = int(update_credit)
                    update_credit -= count
                    if self.bc_schedule.steps:
                        self.agent.loss.bc_weight = self.bc_schedule.value(self.frames)
                    losses = self._update(count) if count else {}
                    if count and self.cfg["collector"]["workers"] > 1:
                        # Worker processes act with their own copy of the policy.
                        self.collector.update_policy_weights_()
                self._write_due_snapshots()
                if self.frames % cfg["logger"]["every_frames"] == 0:
                    row = {**self._flush_diagnostics(), **{f"loss/{k}": v for k, v in losses.items()}}
                    elapsed = time.perf_counter() - started
                    row["time/elapsed_s"] = elapsed
                    row["time/frames_per_s"] = (self.frames - start_frames) / elapsed
                    if self.bc_schedule.steps:
                        row["train/bc_weight"] = self.bc_schedule.value(self.frames)
                    self._log(row)
                if self.frames % cfg["eval"]["every_frames"] == 0:
                    summaries = self._evaluate_and_log()
                    bar.set_postfix({m: round(s.get("success_rate", 0.0), 2) for m, s in summaries.items()})
                if self.frames % cfg["checkpoint_every"] == 0:
                    self._checkpoint()
                    self._start_segment()
                    update_credit = 0.0
            bar.close()
        finally:
            if self.frames > self.last_checkpoint_frames:
                self._checkpoint()
            for sig, handler in previous_handlers.items():
                signal.signal(sig, handler)
            self.collector.shutdown()
        return self.finish(interrupted=self._stop_requested)

    def finish(self, interrupted: bool = False) -> dict[str, Any]:
        """Final evaluation, eval.json and the learning curve; a finished BCF run then resolves its deployment
        (``deployment``: :func:`bcf_trl.trainers.calibration.calibrate_deployment`), keeps it in the checkpoint
        and scores the controller as it deploys in eval.json (metrics.csv's rows stay the trained fusion's)."""
        if getattr(self, "_last_eval", (None,))[0] != self.frames:
            self._evaluate_and_log()
        deployment = None if interrupted else calibrate_deployment(self.cfg, self.agent.policy)
        if deployment is not None:
            policy = self.agent.policy
            novelty = deployment.get("novelty")
            policy.set_deployment(
                deployment["share_reduce"] or policy.share_reduce,
                deployment["ood_gate"] or policy.ood_gate,
                deployment["fusion"],
                None if novelty is None else ObservationNovelty.from_record(novelty).to(self.device),
            )
            self.deployment = deployment
            self._checkpoint()
            summaries, rollouts = self.evaluate(keep_rollouts=self.cfg.get("plot", True))
            self._last_eval = (self.frames, summaries, rollouts)
        _, summaries, rollouts = self._last_eval
        result = {
            "env": self.cfg["env"]["name"],
            "algo": self.cfg["algo"]["name"],
            "prior": self.cfg["prior"]["name"],
            "frames": self.frames,
            "episodes": self.cfg["eval"]["episodes"],
            "seed": self.cfg["eval"]["seed"],
            "device": str(self.device),
            "threads": self.threads,
            "interrupted": interrupted,
            "modes": summaries,
        }
        if deployment is not None:
            result["deployment"] = deployment_summary(deployment)
        (self.run_dir / "eval.json").write_text(json.dumps(result, indent=2))
        plot_learning_curve(self.run_dir / "metrics.csv", self.run_dir / "learning_curve.png", title=f"{self.cfg['algo']['name']} on {self.cfg['env']['name']}")
        if rollouts:
            from bcf_trl.trainers.deployment_plots import plot_deployment

            result["figures"] = [str(p) for p in plot_deployment(self.eval_env, self.agent.policy, rollouts, self.run_dir)]
            (self.run_dir / "eval.json").write_text(json.dumps(result, indent=2))
        self.table = format_table(summaries)
        return result
