"""End-to-end training frames per second (collection + prior + updates) per task, algorithm and ensemble size.

Runs the recipe's Trainer for ``--frames`` frames with the default
configuration of each algorithm (UTD, batch, networks, N = 32 Monte-Carlo
samples; ``--members`` applies to BCF, the baselines train one agent) and reports
frames/s between the end of the warm-up and the last logged step: collection,
the Monte-Carlo prior and the gradient updates, not the final evaluation. Evaluation during the run is disabled.

    python benchmarks/training_fps.py --frames 3000 --members 10 1
    python benchmarks/training_fps.py --frames 3000 --algos bcf sac residual kl corerl mcf ibrl --members 10

Prints one JSON object as its last line.
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
from pathlib import Path

from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from bcf_trl.metrics_log import read_metrics
from bcf_trl.training import Trainer

CONFIG_DIR = Path(__file__).resolve().parents[1] / "recipes" / "config"


def frames_per_second(env: str, members: int | None, frames: int, warmup: int, algo: str = "bcf") -> float:
    """Frames/s of one training run (``members=None``: the algorithm's own ensemble size)."""
    overrides = [
        f"env={env}",
        f"algo={algo}",
        *([f"members={members}"] if members is not None else []),
        f"collector.total_frames={frames}",
        f"optim.warmup_frames={warmup}",
        f"eval.every_frames={frames * 100}",
        f"checkpoint_every={frames * 100}",
        "eval.episodes=1",
        "logger.every_frames=100",
        "logger.backend=none",
        "progress=false",
    ]
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(config_name="config", overrides=overrides)
    with tempfile.TemporaryDirectory() as run_dir:
        Trainer(OmegaConf.to_container(cfg, resolve=True), run_dir).train()
        rows = read_metrics(Path(run_dir) / "metrics.csv")
    # Frames/s over the updating phase only: from the warm-up's end to the last row.
    timed = [r for r in rows if not math.isnan(r.get("time/elapsed_s", math.nan))]
    start = next(r for r in timed if r["frames"] >= warmup)
    end = timed[-1]
    return (end["frames"] - start["frames"]) / (end["time/elapsed_s"] - start["time/elapsed_s"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=3000)
    parser.add_argument("--warmup", type=int, default=1000)
    parser.add_argument("--envs", nargs="+", default=["nav", "panda"])
    parser.add_argument("--members", type=int, nargs="+", default=[10, 1], help="BCF's ensemble sizes")
    parser.add_argument("--algos", nargs="+", default=["bcf"], help="algorithms of bcf_trl.algorithms (trainable ones)")
    args = parser.parse_args()
    result = {"frames": args.frames, "warmup_frames": args.warmup}
    for env in args.envs:
        for algo in args.algos:
            if algo == "bcf":
                for members in args.members:
                    result[f"{env}_m{members}_frames_per_s"] = frames_per_second(env, members, args.frames, args.warmup)
            else:
                result[f"{env}_{algo}_frames_per_s"] = frames_per_second(env, None, args.frames, args.warmup, algo)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
