"""Panda reacher throughput: env steps per second and the priors' call latency.

Figures (medians, after warm-up):
- ``panda_steps_per_s``: one world (n = 1) stepped through TorchRL's ``rollout``
  with random actions (auto-resets included);
- ``panda_steps_per_s_n8``: world-steps per second with eight worlds batched;
- ``raw_kinematics_steps_per_s``: the same physics without TorchRL (q += q_dot dt,
  kinematics, Jacobian, collision) as the floor the env is measured against;
- ``rrmc_us_n1``, ``rrmc_us_n8``: microseconds per RRMC call on 1 and 8 samples
  (one mink QP per sample);
- ``mmc_us_n1``, ``mmc_us_n8``: the same for the manipulability maximiser.

Prints one JSON object as its last line.
"""

from __future__ import annotations

import json
import time

import numpy as np
import torch
from tensordict import TensorDict

from common import median_seconds

from bcf_trl.envs import make_env
from bcf_trl.envs.panda import PandaKinematics, build_panda_model, manipulability
from bcf_trl.envs.panda.kinematics import Q_READY
from bcf_trl.priors import make_controller

ROLLOUT_STEPS = 1000


def _env_steps_per_s(batch: list[int]) -> float:
    env = make_env("panda", batch_size=batch, max_episode_steps=200)
    env.set_seed(0)
    torch.manual_seed(0)
    env.rollout(50, break_when_any_done=False)  # warm-up
    rates = []
    for _ in range(3):
        start = time.perf_counter()
        env.rollout(ROLLOUT_STEPS, break_when_any_done=False)
        rates.append(ROLLOUT_STEPS * max(1, int(np.prod(batch))) / (time.perf_counter() - start))
    return float(np.median(rates))


def _raw_steps_per_s() -> float:
    world = PandaKinematics(build_panda_model())
    rng = np.random.default_rng(0)
    q = np.asarray(Q_READY, dtype=np.float64)
    qdot = rng.uniform(-0.1, 0.1, size=(ROLLOUT_STEPS, 7))

    def run() -> None:
        nonlocal q
        for k in range(ROLLOUT_STEPS):
            q = q + qdot[k] * 0.05
            world.set_configuration(q)
            world.ee_position()
            manipulability(world.jacobian())
            world.contacts()

    return ROLLOUT_STEPS / median_seconds(run, repeats=3, warmup=1)


def _controller_us(name: str, samples: int) -> float:
    env = make_env("panda", batch_size=[samples])
    env.set_seed(0)
    sensors = env.reset().select(("sensors", "qpos"), ("sensors", "goal_pos"))
    sensors = TensorDict(sensors.to_dict(), batch_size=[samples])
    controller = make_controller(name, env)
    return 1e6 * median_seconds(lambda: controller(sensors), repeats=200, warmup=10)


def measure() -> dict:
    """Runs every figure and returns them as a JSON-friendly dict."""
    torch.set_num_threads(1)
    return {
        "panda_steps_per_s": round(_env_steps_per_s([]), 1),
        "panda_steps_per_s_n8": round(_env_steps_per_s([8]), 1),
        "raw_kinematics_steps_per_s": round(_raw_steps_per_s(), 1),
        "rrmc_us_n1": round(_controller_us("rrmc", 1), 1),
        "rrmc_us_n8": round(_controller_us("rrmc", 8), 1),
        "mmc_us_n1": round(_controller_us("mmc", 1), 1),
        "mmc_us_n8": round(_controller_us("mmc", 8), 1),
        "torch_threads": torch.get_num_threads(),
    }


if __name__ == "__main__":
    print(json.dumps(measure()))
