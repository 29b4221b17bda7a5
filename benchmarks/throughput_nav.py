"""Navigation env throughput against bare MuJoCo stepping, and APF latency.

Prints one JSON object on its last line:
  nav_steps_per_s       one world, through TorchRL ``env.step`` (random actions)
  nav_steps_per_s_n8    per world, batch [8]
  nav_raw_steps_per_s   bare MuJoCo of one control step: mj_step2/mj_step1 substeps of at most
                        max_substep_travel at full speed (the classical way to bound the
                        collision depth) + mj_multiRay; a fixed reference for the env's step
  torchrl_step_overhead_us   EnvBase.step time minus the env's own _step, one world
  apf_us_n32            median microseconds of one APF call on 32 tiled samples
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import mujoco
import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).parent))
from common import median_seconds  # noqa: E402

from bcf_trl.envs import make_env  # noqa: E402
from bcf_trl.priors import make_controller  # noqa: E402


def _env_steps_per_s(batch: int, steps: int) -> float:
    env = make_env("nav", batch_size=[batch] if batch > 1 else [])
    env.set_seed(0)
    td = env.reset()
    shape = (batch, 2) if batch > 1 else (2,)
    actions = torch.rand(steps, *shape) * 2 - 1
    for t in range(20):  # warm-up
        td = env.step(td.set("action", actions[t]))["next"]
    start = time.perf_counter()
    for t in range(steps):
        out = env.step(td.set("action", actions[t]))
        td = out["next"]
        if td["done"].any():
            td = env.reset(td.set("_reset", td["done"].clone()))
    return steps * batch / (time.perf_counter() - start)


def _own_step_us(steps: int) -> tuple[float, float]:
    env = make_env("nav")
    env.set_seed(0)
    td = env.reset().set("action", torch.zeros(2))
    own = median_seconds(lambda: env._step(td), repeats=steps)
    full = median_seconds(lambda: env.step(td.clone()), repeats=steps)
    env.reset()
    return own * 1e6, full * 1e6


def _raw_steps_per_s(steps: int) -> float:
    env = make_env("nav")
    env.set_seed(0)
    env.reset()
    world = env.worlds[0]
    model, data = world.model, world.data
    nray = env.laser_beams
    vec = np.zeros((nray, 3))
    vec[:, 0] = np.cos(env.beam_angles)
    vec[:, 1] = np.sin(env.beam_angles)
    vec = vec.reshape(-1)
    dist = np.zeros(nray)
    geomid = np.zeros(nray, dtype=np.int32)
    groups = np.array([1, 0, 0, 0, 0, 0], dtype=np.uint8)
    pnt = np.array([0.0, 0.0, env.laser_height])
    start = time.perf_counter()
    substeps = max(1, math.ceil(env.max_linear_velocity * env.control_dt / env.collision_tolerance))
    model.opt.timestep = env.control_dt / substeps
    for _ in range(steps):
        for _ in range(substeps):
            data.qvel[:] = (0.0, 0.0, 0.5)  # spin in place: never collides, same work per step
            mujoco.mj_step2(model, data)
            mujoco.mj_step1(model, data)
        pnt[0], pnt[1] = data.qpos[0], data.qpos[1]
        mujoco.mj_multiRay(model, data, pnt, vec, groups, 1, world.index.robot_body, geomid, dist, None, nray, env.laser_range)
    return steps / (time.perf_counter() - start)


def _apf_us(samples: int = 32, repeats: int = 2000) -> float:
    env = make_env("nav")
    env.set_seed(0)
    td = env.reset()
    controller = make_controller("apf", env)
    tiled = td.select(*controller.in_keys).expand(samples).clone()
    tiled.set(("sensors", "laser"), tiled.get(("sensors", "laser")) + 0.05 * torch.randn(samples, env.laser_beams))
    with torch.no_grad():
        return median_seconds(lambda: controller(tiled), repeats=repeats, warmup=50) * 1e6


def measure() -> dict:
    """Runs every figure of this benchmark once (about 20 s on 2 cores).

    Returns:
        The figures, by name.
    """
    torch.set_num_threads(1)
    own_us, full_us = _own_step_us(2000)
    result = {
        "nav_steps_per_s": _env_steps_per_s(1, 3000),
        "nav_steps_per_s_n8": _env_steps_per_s(8, 800),
        "nav_raw_steps_per_s": _raw_steps_per_s(3000),
        "nav_own_step_us": own_us,
        "torchrl_step_overhead_us": full_us - own_us,
        "apf_us_n32": _apf_us(),
    }
    return {k: round(v, 1) for k, v in result.items()}


if __name__ == "__main__":
    print(json.dumps(measure()))
