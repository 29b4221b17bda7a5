"""BCF's share gate and its calibration, against float64 computations written here from the definitions.

The gate hands the prior the share ``clip((s - low) / (high - low), 0, 1)`` of the action, ``s`` the policy's
action-units spread; its thresholds are two quantiles of ``s`` on the policy's own rollouts. The references
below compute the spread by a Monte Carlo of each member's tanh-Gaussian and the quantiles with numpy.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from bcf_trl.core.exceptions import ConfigError
from bcf_trl.modules.ensemble import EnsembleActor
from bcf_trl.modules.fusion import MIN_DISAGREEMENT, check_share_gate, gate_share
from bcf_trl.modules.policy import BCFPolicy
from bcf_trl.priors import ControlPrior
from bcf_trl.trainers.calibration import calibrate_gate
from test_bcf_policy import PRIOR_ACTION, ConstantController, FixedHead

REPO = Path(__file__).resolve().parents[1]
SIGMA_D = 0.5
PRIOR = PRIOR_ACTION.double().numpy()
# Members that disagree moderately on the first dimension and strongly on the second.
LOCS = [[0.2, -1.0], [0.6, -0.2], [1.0, 0.5]]
SCALES = [[0.3, 0.2], [0.2, 0.4], [0.4, 0.3]]


def make_policy(gate, spread="action_disagreement", reduce="none"):
    actor = EnsembleActor(FixedHead(LOCS, SCALES), len(LOCS))
    prior = ControlPrior(ConstantController(), sigma_d=SIGMA_D, sigma_model=0.0, num_samples=4, space="atanh_mean")
    return BCFPolicy(actor, prior, mode="bcf", fusion="blend", policy_spread=spread, share_reduce=reduce, share_gate=gate)


def observation(batch=3):
    return TensorDict({"observation": torch.randn(batch, 5), "sensors": {"x": torch.randn(batch, 2)}}, [batch])


def reference_spread(spread):
    """The policy's action-units spread per dimension, by a float64 Monte Carlo of each member's tanh(u)."""
    mu, sd = np.array(LOCS), np.array(SCALES)
    actions = np.tanh(mu[None] + sd[None] * np.random.default_rng(5).standard_normal((2_000_000, 1, 1)))
    variance = np.maximum(actions.mean(0).std(0), MIN_DISAGREEMENT) ** 2
    if spread == "action_mixture":
        variance = variance + actions.var(0).mean(0)
    return np.sqrt(variance)


def test_gate_is_the_piecewise_linear_map():
    spread = torch.tensor([0.0, 0.1, 0.15, 0.2, 0.25, 0.3, 0.7])
    expected = torch.tensor([0.0, 0.0, 0.0, 0.2, 0.4, 0.6, 1.0])
    assert torch.allclose(gate_share(spread, 0.15, 0.4), expected, atol=1e-7)


@pytest.mark.parametrize("reduce", ["none", "max", "mean"])
@pytest.mark.parametrize("spread", ["action_disagreement", "action_mixture"])
def test_gated_share_and_action_match_the_definition(spread, reduce):
    low, high = 0.1, 0.45
    s = reference_spread(spread)
    share = np.clip((s - low) / (high - low), 0.0, 1.0)
    if reduce != "none":
        share = np.full_like(share, share.max() if reduce == "max" else share.mean())
    action = share * PRIOR + (1 - share) * np.tanh(np.array(LOCS).mean(0))
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td = make_policy((low, high), spread, reduce)(observation())
    # The gate scales the Monte Carlo's error in the spread (about 1e-4) by 1 / (high - low).
    tolerance = 2e-4 / (high - low)
    assert torch.allclose(td["prior_share"].double(), torch.as_tensor(share).expand(3, 2), atol=tolerance)
    assert torch.allclose(td["action"].double(), torch.as_tensor(action).expand(3, 2), atol=tolerance)


def test_gate_below_the_spread_hands_the_prior_the_action_and_above_it_the_policy():
    s = reference_spread("action_disagreement")
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        prior_acts = make_policy((0.0, float(s.min()) * 0.5))(observation())
        policy_acts = make_policy((float(s.max()) * 2, float(s.max()) * 3))(observation())
    assert torch.allclose(prior_acts["action"], PRIOR_ACTION.expand(3, 2), atol=1e-6)
    assert torch.allclose(policy_acts["action"].double(), torch.as_tensor(np.tanh(np.array(LOCS).mean(0))).expand(3, 2), atol=1e-6)


@pytest.mark.parametrize(
    "gate, message",
    [
        ((0.3, 0.1), r"share_gate: expected finite 0 <= low < high, got \[0\.3, 0\.1\]"),
        ((-0.1, 0.2), r"share_gate: expected finite 0 <= low < high"),
        ((0.1, float("nan")), r"share_gate: expected finite 0 <= low < high"),
        ((0.1,), r"share_gate: expected \[low, high\] \(action units\), got \(0\.1,\)"),
        ("abc", r"share_gate: expected \[low, high\]"),
    ],
)
def test_bad_gate_is_one_line_naming_it(gate, message):
    with pytest.raises(ConfigError, match=message):
        check_share_gate(gate)
    with pytest.raises(ConfigError, match=message):
        make_policy(gate)


def test_gate_on_a_pre_squash_spread_is_refused():
    with pytest.raises(ConfigError, match="share_gate: gates a spread in action units; policy_spread must be one of"):
        make_policy((0.1, 0.3), spread="mixture")


def synthetic_rollout():
    """Three worlds of six steps; world 0 is done at steps 2 and 4, world 1 never, world 2 at its last step."""
    generator = torch.Generator().manual_seed(0)
    loc = torch.randn(3, 6, 4, 2, generator=generator)
    done = torch.zeros(3, 6, 1, dtype=torch.bool)
    done[0, 2] = done[0, 4] = done[2, 5] = True
    return TensorDict(
        {"ensemble_loc": loc, "ensemble_scale": torch.full_like(loc, 1e-6), "next": {"done": done}}, [3, 6]
    )


@pytest.mark.parametrize("reduce", ["max", "none"])
def test_calibration_is_the_quantiles_of_the_first_episodes_spread(reduce):
    rollout = synthetic_rollout()
    # Members with a vanishing own std execute tanh of their means: the spread is the std over members of those.
    actions = np.tanh(rollout["ensemble_loc"].double().numpy())
    spread = np.maximum(actions.std(-2), MIN_DISAGREEMENT)
    first = [spread[0, :3], spread[1], spread[2]]  # world 0's first episode ends at its first done
    values = np.concatenate([s.max(-1) if reduce == "max" else s.reshape(-1) for s in first])
    result = calibrate_gate(rollout, "action_disagreement", reduce, (0.25, 0.9))
    assert result["states"] == values.size == (15 if reduce == "max" else 30)
    assert np.allclose(result["share_gate"], np.quantile(values, [0.25, 0.9]), atol=1e-9)
    assert result["max"] == pytest.approx(values.max(), abs=1e-9)


def test_calibration_refuses_bad_quantiles():
    with pytest.raises(ConfigError, match=r"quantiles: expected 0 <= q_low < q_high <= 1, got \[0\.5, 1\.5\]"):
        calibrate_gate(synthetic_rollout(), "action_disagreement", "max", (0.5, 1.5))
    with pytest.raises(ConfigError, match="quantiles: expected finite 0 <= low < high"):
        calibrate_gate(synthetic_rollout(), "action_disagreement", "max", (0.9, 0.5))


def test_calibrate_gate_writes_a_gated_deploy_file_the_loader_runs(tmp_path):
    out = tmp_path / "bcf" / "seed0" / "policy.pt"
    proc = subprocess.run(
        [sys.executable, str(REPO / "recipes" / "calibrate_gate.py"), "--file", "results/nav/bcf/seed0/policy.pt",
         "--episodes", "2", "--quantiles", "0.5", "0.95", "--out", str(out)],
        capture_output=True, text=True, timeout=300, cwd=REPO, env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    assert proc.returncode == 0, proc.stderr
    record = json.loads(proc.stdout.strip().splitlines()[-1])
    assert record == json.loads((out.parent / "gate.json").read_text())
    low, high = record["share_gate"]
    assert 0 <= low < high and 2 <= record["states"] <= 2 * 500
    from bcf_trl import load
    from bcf_trl.core.checkpoint import load_checkpoint

    config = load_checkpoint(out)["config"]
    assert (config["fusion"], config["policy_spread"], config["share_reduce"]) == ("blend", "action_disagreement", "max")
    assert config["share_gate"] == pytest.approx([low, high])
    policy = load(out)._policy  # the policy the loader rebuilt from the file
    assert policy.fusion_rule == "blend" and policy.share_gate == pytest.approx((low, high))


def test_calibrate_gate_refuses_a_file_that_is_not_bcf(tmp_path):
    proc = subprocess.run(
        [sys.executable, str(REPO / "recipes" / "calibrate_gate.py"), "--file", "results/nav/ibrl/seed0/policy.pt",
         "--out", str(tmp_path / "x.pt")],
        capture_output=True, text=True, timeout=300, cwd=REPO, env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 2 and len(lines) == 1 and "--file" in lines[0] and "not a BCF run" in lines[0], proc.stderr
