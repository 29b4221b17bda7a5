"""Latency of ``DeployedBCF.act`` for one navigation observation (M = 10 members, N = 32 samples).

The deployment object wraps a freshly built (untrained) agent: latency does
not depend on the weights. The prior is the task's APF controller with the
laser's Monte-Carlo noise; the observation is the first one of a seeded
episode. Every mode (bcf, policy, prior) is timed, in alternation, with the
default (one intra-op thread inside ``act``) and with the process's threads
(``*_all_threads``), next to the BCFPolicy module called through TensorDict
(``bcf_policy_module``), and the two halves of a BCF action: the ensemble
network alone and the Monte-Carlo prior alone (one thread unless ``*_all_threads``).

Prints one JSON object as its last line; the headline figures are
``bcf_us`` / ``bcf_hz`` (the default) and ``target_hz`` (1000).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from torchrl.envs.utils import ExplorationType, set_exploration_type

from common import interleaved_medians

from bcf_trl.agent import make_agent
from bcf_trl.deploy import DeployedBCF
from bcf_trl.policies import DEPLOY_MODES
from bcf_trl.training import make_task_env

TARGET_HZ = 1000.0
CONFIG_DIR = Path(__file__).resolve().parents[1] / "recipes" / "config"


def nav_config(members: int, samples: int) -> dict:
    """The recipe's default nav configuration with ``members`` and ``samples``."""
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(config_name="config", overrides=["env=nav", f"members={members}", f"mc_samples={samples}"])
    return OmegaConf.to_container(cfg, resolve=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--members", type=int, default=10)
    parser.add_argument("--samples", type=int, default=32)
    parser.add_argument("--repeats", type=int, default=500)
    args = parser.parse_args()
    torch.manual_seed(0)
    cfg = nav_config(args.members, args.samples)
    env = make_task_env(cfg, 1)
    agent = make_agent(cfg, env)
    env.set_seed(0)
    first = env.reset()[0]
    sensors = {"observation": first["observation"].numpy()}
    sensors.update({name: value.numpy() for name, value in first["sensors"].items()})
    # The default (one intra-op thread inside act) against the process's thread count.
    default = DeployedBCF.from_agent(agent, env)
    threaded = DeployedBCF.from_agent(agent, env, single_thread=False)

    calls = {}
    for mode in DEPLOY_MODES:
        calls[mode] = lambda mode=mode: default.act(sensors, mode)
        calls[f"{mode}_all_threads"] = lambda mode=mode: threaded.act(sensors, mode)
    # Reference points in the same run: the BCFPolicy module through TensorDict
    # (what a TorchRL collector calls), and the two halves of a BCF action.
    frame = first.select("observation", "sensors")
    obs = first["observation"]
    sensor_td = frame.select("sensors")

    def module_call():
        with torch.inference_mode(), set_exploration_type(ExplorationType.DETERMINISTIC):
            return agent.policy(frame.clone())

    def network_call():
        with torch.inference_mode():
            return agent.actor_network(obs.expand(args.members, *obs.shape))

    def prior_call():
        with torch.inference_mode():
            return agent.policy.prior(sensor_td.clone())

    def one_thread(fn):
        def call():
            threads = torch.get_num_threads()
            torch.set_num_threads(1)
            try:
                return fn()
            finally:
                torch.set_num_threads(threads)

        return call

    calls.update(
        {
            "bcf_policy_module_all_threads": module_call,
            "bcf_policy_module": one_thread(module_call),
            "ensemble_network": one_thread(network_call),
            "control_prior": one_thread(prior_call),
        }
    )
    medians = interleaved_medians(calls, repeats=args.repeats, warmup=50)
    result = {
        "env": "nav",
        "members": args.members,
        "mc_samples": args.samples,
        "hidden": [256, 256],
        "threads": torch.get_num_threads(),
        "repeats": args.repeats,
        "target_hz": TARGET_HZ,
    }
    for name, seconds in medians.items():
        result[f"{name}_us"] = round(seconds * 1e6, 1)
        result[f"{name}_hz"] = round(1.0 / seconds, 1)
    result["meets_target"] = result["bcf_hz"] >= TARGET_HZ
    print(json.dumps(result))


if __name__ == "__main__":
    main()
