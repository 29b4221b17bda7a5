"""Calibrate BCF's share gate on a trained file's own training distribution, and write the gated deploy file.

    python recipes/calibrate_gate.py --file results/nav/bcf/seed0/policy.pt --episodes 20 --seed 1000 \
        --quantiles 0.5 0.95 --out runs/gate/nav_q50_95/bcf/seed0/policy.pt

BCF (the file's own fusion) is rolled out deterministically on ``EPISODES`` episodes of the file's training
distribution (its own env options), seeded ``SEED``: keep it apart from the evaluation seeds the gated file
is then scored on. On every state of those episodes the policy's action-units spread (``--spread``; reduced
over the action by ``--share-reduce``) is read, and its two ``--quantiles`` become the gate's ``[low, high]``
(``bcf_trl.trainers.calibration``). The output is the same networks under the gated blend
(``fusion=blend``, the spread, the reduction, ``share_gate``), a deploy file that ``recipes/evaluate.py`` and
``recipes/deploy_table.py`` read like any other. The last line of stdout is the calibration as JSON (also
written beside the file as ``gate.json``).

Two other outputs: ``--as-ood-gate`` keeps the file's own fusion and writes the two quantiles of the largest
dimension's action disagreement as its ``ood_gate``, a floor on the prior's share; ``--default-deployment`` writes the
file as a run of today's configuration deploys it (the task's ``deployment`` block, resolved by the trainer's own
``calibrate_deployment``), for files trained before the block existed:

    python recipes/calibrate_gate.py --file results/panda/budget_50k/bcf/seed0/policy.pt --default-deployment \
        --out runs/default_deploy/panda50k/bcf/seed0/policy.pt

``--deployment KEY=VALUE ...`` sets entries of that block first, e.g. a novelty detector for navigation:

    python recipes/calibrate_gate.py --file results/nav/bcf/seed0/policy.pt --default-deployment \
        --deployment 'novelty_gate=[0.9,0.99]' --out runs/gate/nav_novelty_q90_q99/bcf/seed0/policy.pt
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from cli import deploy_file_exists, fail, one_line_errors

CONFIG_DIR = Path(__file__).resolve().parent / "config"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--file", type=Path, required=True, help="a BCF deploy file (or a training checkpoint)")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=1000, help="seed of the calibration episodes")
    parser.add_argument("--quantiles", nargs=2, type=float, default=[0.5, 0.95], metavar=("Q_LOW", "Q_HIGH"))
    parser.add_argument("--spread", default="action_disagreement", help="action_disagreement | action_mixture")
    parser.add_argument("--share-reduce", default="max", help="none | max | mean")
    parser.add_argument("--as-ood-gate", action="store_true",
                        help="write the gate as a floor on the file's own share (ood_gate; the largest dimension's "
                             "action disagreement) instead of replacing the fusion by the gated blend")
    parser.add_argument("--default-deployment", action="store_true",
                        help="resolve the task's default deployment (recipes/config/deployment_env/<env>.yaml: its "
                             "share_reduce and calibrated ood_gate) as a finished training run does, for a file "
                             "trained before it existed; --episodes, --seed and --quantiles are then the config's")
    parser.add_argument("--deployment", nargs="+", default=[], metavar="KEY=VALUE",
                        help="with --default-deployment: entries of the deployment block to set over the task's "
                             "(e.g. novelty_gate=[0.9,0.99]), as hydra overrides of deployment.KEY")
    parser.add_argument("--out", type=Path, required=True, help="the gated deploy file to write")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    if not deploy_file_exists(args.file):
        fail(f"--file: no such file {str(args.file)!r}")
    if args.episodes < 1:
        fail(f"--episodes: expected a positive integer, got {args.episodes}")
    if args.as_ood_gate and (args.spread, args.share_reduce) != ("action_disagreement", "max"):
        fail("--as-ood-gate: the floor reads the largest dimension's action disagreement; "
             "leave --spread action_disagreement and --share-reduce max")
    if args.deployment and not args.default_deployment:
        fail("--deployment: sets entries of the default deployment; add --default-deployment")
    bad = [entry for entry in args.deployment if "=" not in entry or entry.startswith("=")]
    if bad:
        fail(f"--deployment: expected KEY=VALUE entries, got {bad}")
    if args.out.exists() and args.out.resolve() == args.file.resolve():
        fail(f"--out: {str(args.out)!r} is the input file; write the gated file elsewhere")

    with one_line_errors():
        from bcf_trl.config.compose import compose_config
        from bcf_trl.core.checkpoint import is_deploy_file, load_checkpoint
        from bcf_trl.core.exceptions import ConfigError
        from bcf_trl.deploy.deploy_file import deploy_state, write_deploy_file
        from bcf_trl.reports.evaluate_cli import prepare_evaluation
        from bcf_trl.trainers.calibration import calibrate_gate, gated_config, ood_gated_config
        from bcf_trl.trainers.evaluation import rollout_mode

        state = load_checkpoint(args.file)
        algo = state["algo"] if is_deploy_file(state) else state["config"]["algo"]["name"]
        if algo != "bcf":
            raise ConfigError(f"--file: {str(args.file)!r} is not a BCF run; the gate fuses BCF's ensemble with its prior")
        env_name = state["env_name"]
        if args.default_deployment:
            overrides = [f"env={env_name}", *(f"deployment.{entry}" for entry in args.deployment)]
            write_default_deployment(state, args.file, args.out, compose_config(CONFIG_DIR, "config", overrides))
            return
        command = [f"env={env_name}", f"checkpoint={args.file}", f"episodes={args.episodes}", f"seed={args.seed}", "progress=false"]
        _, env, agent, _ = prepare_evaluation(compose_config(CONFIG_DIR, "evaluate", command), command)
        rollout = rollout_mode(env, agent.policy, "bcf", args.seed)
        env.close()
        calibration = calibrate_gate(rollout, args.spread, args.share_reduce, args.quantiles)
        if not is_deploy_file(state):
            state = deploy_state(args.file)
        if args.as_ood_gate:
            config = ood_gated_config(state["config"], calibration["share_gate"])
        else:
            config = gated_config(state["config"], calibration["share_gate"], args.spread, args.share_reduce)
        state = {**state, "config": config}
        write_deploy_file(state, args.out)
        record = {"file": str(args.file), "out": str(args.out), "env": env_name, "episodes": args.episodes,
                  "seed": args.seed, "spread": args.spread, "share_reduce": args.share_reduce,
                  "as_ood_gate": args.as_ood_gate, **calibration}
        (args.out.parent / "gate.json").write_text(json.dumps(record, indent=2) + "\n")
        print(json.dumps(record))


def write_default_deployment(state: dict, file: Path, out: Path, task_cfg: dict) -> None:
    """``file`` deployed as a run of today's configuration deploys: the task's ``deployment`` block resolved by
    the trainer's own function on the file's networks and fusion, written as ``export`` writes it."""
    from bcf_trl.algorithms.agent import make_agent
    from bcf_trl.config.task_env import make_task_env
    from bcf_trl.config.validate import deployed_config, deployment_summary, validate_deployment
    from bcf_trl.core.checkpoint import is_deploy_file
    from bcf_trl.core.exceptions import ConfigError
    from bcf_trl.deploy.deploy_file import deploy_state, write_deploy_file
    from bcf_trl.trainers.calibration import calibrate_deployment

    if not is_deploy_file(state):
        state = deploy_state(file)
    trained = state["config"]
    if (trained.get("deployment") or {}).get("resolved"):
        raise ConfigError(f"--file: {str(file)!r} already deploys with a resolved deployment")
    block = task_cfg["deployment"]
    validate_deployment(block)
    cfg = {**trained, "deployment": block}
    agent = make_agent(cfg, make_task_env(cfg, 1))
    agent.load_policy_state_dict(state["policy"])
    resolved = calibrate_deployment(cfg, agent.policy)
    if resolved is None:
        raise ConfigError(f"--default-deployment: env={state['env_name']} deploys BCF as it trains; nothing to write")
    write_deploy_file({**state, "config": deployed_config(cfg, resolved)}, out)
    record = {"file": str(file), "out": str(out), "env": state["env_name"], **deployment_summary(resolved)}
    (out.parent / "gate.json").write_text(json.dumps(record, indent=2) + "\n")
    print(json.dumps(record))


if __name__ == "__main__":
    main()
