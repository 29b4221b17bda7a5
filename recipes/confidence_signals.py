"""Which signal tells BCF its policy is wrong: AUROC of every candidate, on states of trained deploy files.

    python recipes/confidence_signals.py --env panda --files results/panda/budget_110k/bcf_bc0/seed{0,1,2}/policy.pt \
        --episodes 20 --seed 0 --out results/panda/confidence/budget_110k.json
    python recipes/confidence_signals.py --env nav --files results/nav/bcf/seed{0,1,2}/policy.pt \
        --episodes 20 --seed 0 --out results/nav/confidence/bcf_20k.json

For each file and condition set (``train`` and the sets outside the training distribution: nav's unseen arenas;
the reacher's goals behind the robot, above the box, and beside it), the deploy modes ``bcf`` and ``policy`` are
rolled out on the same seeded episodes, and every candidate signal is computed on every state of each world's
first episode (``bcf_trl.modules.confidence.ensemble_signals``, the prior's share of the product's precision (today's
signal, computed in both modes), the gap
between the policy's and the prior's actions, and the observation's novelty (its standardised distance to the
nearest state of BCF's rollouts of 20 calibration episodes of the training distribution, seed 1000:
``bcf_trl.modules.novelty``, a signal that does not come from the ensemble); from a full checkpoint also the critics' disagreement about Q at
the policy's mean action, absolute and relative to |Q|, the signal CHEQ gates on). Two questions, each as an AUROC per signal (1: the signal is
higher on every positive state than on every negative one; 0.5: no better than chance):

- ``ood``: states of ``train`` (negative) against states of each other set (positive), on the trajectories of
  each mode;
- ``policy_fails``: on the policy alone's trajectories over all sets, states of episodes it fails (positive)
  against states of episodes it succeeds in; and the same per episode, with each signal averaged over the episode.

The AUROCs pool the states of all files. The JSON (also the last line of stdout) holds every number; a
markdown table is written beside it.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from cli import deploy_file_exists, fail, one_line_errors

CONFIG_DIR = Path(__file__).resolve().parent / "config"

# Goals outside the reacher's training box beyond the deployment table's two sets: beside the box (+y),
# and between the base and the box. Every set keeps the other coordinates of the training region.
EXTRA_SETS = {"panda": {"side": ["env.goal_region.x=[0.0,0.3]", "env.goal_region.y=[0.4,0.6]"]}}
MODES = ("bcf", "policy")
# The novelty detector's reference rollouts: the deployment block's defaults (recipes/config/config.yaml).
CALIBRATION_EPISODES, CALIBRATION_SEED = 20, 1000


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", required=True, choices=["nav", "panda"])
    parser.add_argument("--files", nargs="+", type=Path, required=True, help="deploy files or checkpoints of BCF runs")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    for path in args.files:
        if not deploy_file_exists(path):
            fail(f"--files: no such file {str(path)!r}")

    with one_line_errors():
        import torch

        from bcf_trl.config.compose import compose_config
        from bcf_trl.core.checkpoint import is_deploy_file, load_checkpoint
        from bcf_trl.modules.confidence import ensemble_signals, signal_table
        from bcf_trl.modules.novelty import ObservationNovelty
        from bcf_trl.reports.deployment_table import CONDITION_SETS
        from bcf_trl.reports.evaluate_cli import prepare_evaluation
        from bcf_trl.trainers.calibration import calibrate_novelty, episode_states
        from bcf_trl.trainers.diagnostics import member_q_values
        from bcf_trl.trainers.evaluation import rollout_mode

        sets = {**CONDITION_SETS[args.env], **EXTRA_SETS.get(args.env, {})}
        # states[mode][set] -> {signal: [states]}; episodes[set] -> per-episode (signals, failed) of the policy alone
        states: dict[str, dict[str, dict[str, list]]] = {m: {s: {} for s in sets} for m in MODES}
        policy_states: dict[str, list] = {"failed": []}
        episode_rows: dict[str, list] = {"failed": []}
        for path in args.files:
            critics = not is_deploy_file(load_checkpoint(path))  # a deploy file holds no critics
            # The novelty detector a deployment would fit: BCF's rollouts of the training distribution, on the
            # calibration episodes (seeds apart from the evaluation's).
            command = [f"env={args.env}", f"checkpoint={path}", f"episodes={CALIBRATION_EPISODES}", f"seed={CALIBRATION_SEED}", "progress=false"]
            _, env, agent, _ = prepare_evaluation(compose_config(CONFIG_DIR, "evaluate", command), command)
            calibration = rollout_mode(env, agent.policy, "bcf", CALIBRATION_SEED)
            env.close()
            detector = ObservationNovelty.from_record(calibrate_novelty(calibration, [0.9, 0.99])["novelty"])
            for condition, overrides in sets.items():
                command = [
                    f"env={args.env}", f"checkpoint={path}", f"episodes={args.episodes}", f"seed={args.seed}",
                    "progress=false", *overrides,
                ]
                cfg = compose_config(CONFIG_DIR, "evaluate", command)
                # The set's env options replace the file's own (the rest of its env is the trained one).
                _, env, agent, _ = prepare_evaluation(cfg, command)
                print(f"{path} {condition}", flush=True)
                for mode in MODES:
                    rollout = rollout_mode(env, agent.policy, mode, args.seed)
                    metrics = env.episode_metrics(rollout)
                    in_episode = episode_states(rollout)  # [episodes, T]: each world's first episode
                    steps = in_episode.shape[-1]
                    loc = rollout.get("ensemble_loc").reshape(-1, steps, *rollout.get("ensemble_loc").shape[-2:])
                    scale = rollout.get("ensemble_scale").reshape(loc.shape)
                    signals = ensemble_signals(loc, scale)  # [episodes, T]
                    # The share the product would give the prior here (in policy mode nothing is fused).
                    policy_var = rollout.get("policy_scale").double().square()
                    prior_var = rollout.get("prior_presquash_scale").double().square()
                    share = policy_var / (policy_var + prior_var)
                    signals["prior_share"] = share.reshape(-1, steps, loc.shape[-1]).mean(-1)
                    if critics:
                        # CHEQ's signal: the members' disagreement about Q at the policy's own mean action.
                        obs = rollout.get("observation").reshape(-1, rollout.get("observation").shape[-1])
                        act = torch.tanh(rollout.get("policy_loc")).reshape(obs.shape[0], -1)
                        q = member_q_values(agent.loss, obs, act)  # [M, B]
                        signals["critic_disagreement"] = q.std(0, unbiased=False).double().reshape(-1, steps)
                        relative = q.std(0, unbiased=False) / q.mean(0).abs().clamp_min(1e-6)
                        signals["critic_relative_disagreement"] = relative.double().reshape(-1, steps)
                    observation = rollout.get("observation")
                    signals["observation_novelty"] = detector.distance(observation).double().reshape(-1, steps)
                    gap = torch.tanh(rollout.get("policy_loc")) - rollout.get("prior_loc")
                    signals["policy_prior_gap"] = gap.reshape(-1, steps, loc.shape[-1]).double().abs().mean(-1)
                    for name, value in signals.items():
                        states[mode][condition].setdefault(name, []).append(value[in_episode])
                    if mode == "policy":
                        failed = ~metrics["success"].reshape(-1).bool()
                        per_state_failed = failed[:, None].expand(-1, steps)[in_episode]
                        policy_states["failed"].append(per_state_failed)
                        episode_rows["failed"].append(failed)
                        for name, value in signals.items():
                            policy_states.setdefault(name, []).append(value[in_episode])
                            lengths = in_episode.sum(-1)
                            episode_rows.setdefault(name, []).append((value * in_episode).sum(-1) / lengths)

        cat = lambda parts: {k: torch.cat(v) for k, v in parts.items()}  # noqa: E731
        result: dict = {"env": args.env, "files": [str(p) for p in args.files], "episodes": args.episodes,
                        "seed": args.seed, "sets": {k: list(v) for k, v in sets.items()}, "ood": {}, "policy_fails": {}}
        for mode in MODES:
            train = cat(states[mode]["train"])
            result["ood"][mode] = {}
            others = [s for s in sets if s != "train"]
            for condition in others:
                result["ood"][mode][condition] = signal_table(train, cat(states[mode][condition]))
            if len(others) > 1:
                pooled = {k: torch.cat([torch.cat(states[mode][c][k]) for c in others]) for k in train}
                result["ood"][mode]["all"] = signal_table(train, pooled)
        for level, rows in (("states", policy_states), ("episodes", episode_rows)):
            table = cat(rows)
            failed = table.pop("failed")
            result["policy_fails"][level] = {"failed": int(failed.sum()), "total": int(failed.numel())}
            if 0 < int(failed.sum()) < failed.numel():
                result["policy_fails"][level]["signals"] = signal_table(
                    {k: v[~failed] for k, v in table.items()}, {k: v[failed] for k, v in table.items()}
                )

        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2))
        args.out.with_suffix(".md").write_text(markdown(result))
        print(markdown(result))
        print(json.dumps(result))


def markdown(result: dict) -> str:
    """One table: a row per signal, a column per question (AUROC, the negative and positive means)."""
    columns: list[tuple[str, dict]] = []
    for mode, by_set in result["ood"].items():
        for condition, table in by_set.items():
            columns.append((f"ood {condition} ({mode})", table))
    for level, block in result["policy_fails"].items():
        if "signals" in block:
            columns.append((f"policy fails, {level} ({block['failed']}/{block['total']})", block["signals"]))
    names = list(columns[0][1]) if columns else []
    lines = ["| signal | " + " | ".join(c for c, _ in columns) + " |", "|---|" + "---|" * len(columns)]
    for name in names:
        cells = [f"{t[name]['auroc']:.2f} ({t[name]['mean_negative']:.3g} / {t[name]['mean_positive']:.3g})" for _, t in columns]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
