"""The novelty detector and BCF's share under it, against float64 computations written here from the definitions.

The detector scores an observation by its Euclidean distance, in units standardised by the reference set's mean
and std, to the nearest reference observation, and gates it linearly between two thresholds; its thresholds are
quantiles of the reference states' distances to the nearest state of another episode. Under it BCF's share is
``g * share_product + (1 - g) * share_familiar``, the familiar share that of the members' disagreement about the
executed action. The references below use numpy loops and a Monte Carlo of each member's tanh-Gaussian.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

import bcf_trl.modules.novelty as novelty_module
from bcf_trl.config.validate import validate_deployment
from bcf_trl.core.exceptions import ConfigError
from bcf_trl.modules.ensemble import EnsembleActor
from bcf_trl.modules.fusion import MIN_DISAGREEMENT
from bcf_trl.modules.novelty import ObservationNovelty, nearest_distance
from bcf_trl.modules.policy import BCFPolicy
from bcf_trl.priors import ControlPrior
from bcf_trl.trainers.calibration import calibrate_novelty
from test_bcf_policy import PRIOR_ACTION, ConstantController, FixedHead

SIGMA_D = 0.5
LOCS = [[0.2, -1.0], [0.6, -0.2], [1.0, 0.5]]
SCALES = [[0.3, 0.2], [0.2, 0.4], [0.4, 0.3]]


def brute_nearest(points: np.ndarray, reference: np.ndarray) -> np.ndarray:
    return np.array([min(np.sqrt(((p - r) ** 2).sum()) for r in reference) for p in points])


def test_nearest_distance_is_the_smallest_pairwise_distance_across_chunks(monkeypatch):
    rng = np.random.default_rng(0)
    points, reference = rng.normal(size=(9, 4)), rng.normal(size=(23, 4))
    monkeypatch.setattr(novelty_module, "CHUNK", 5)  # five blocks, the last one short
    got = nearest_distance(torch.as_tensor(points), torch.as_tensor(reference)).numpy()
    np.testing.assert_allclose(got, brute_nearest(points, reference), rtol=1e-10)


def test_detector_standardises_by_the_reference_and_gates_linearly():
    rng = np.random.default_rng(1)
    reference = rng.normal(size=(40, 3)) * np.array([0.1, 2.0, 30.0]) + np.array([1.0, -5.0, 100.0])
    points = reference[:6] + rng.normal(size=(6, 3)) * np.array([0.1, 2.0, 30.0])
    low, high = 0.4, 1.6
    detector = ObservationNovelty(torch.as_tensor(reference), [low, high])
    mean, std = reference.mean(0), reference.std(0, ddof=1)
    distance = brute_nearest((points - mean) / std, (reference - mean) / std)
    got = detector.distance(torch.as_tensor(points, dtype=torch.float32)).squeeze(-1).double().numpy()
    np.testing.assert_allclose(got, distance, rtol=1e-4, atol=1e-5)  # float32 buffers
    gate = detector(torch.as_tensor(points, dtype=torch.float32)).squeeze(-1).double().numpy()
    np.testing.assert_allclose(gate, np.clip((distance - low) / (high - low), 0.0, 1.0), atol=1e-4)
    # A reference state is at distance 0; a non-finite observation is novel.
    assert float(detector.distance(torch.as_tensor(reference[:1], dtype=torch.float32))) == pytest.approx(0.0, abs=1e-5)
    assert float(detector(torch.tensor([[float("nan"), 0.0, 0.0]]))) == 1.0
    # The record rebuilds the same detector.
    again = ObservationNovelty.from_record(detector.record())
    assert torch.equal(again(torch.as_tensor(points, dtype=torch.float32)), detector(torch.as_tensor(points, dtype=torch.float32)))


@pytest.mark.parametrize(
    "reference, gate, message",
    [
        (torch.zeros(1, 3), [0.1, 0.2], r"novelty: the reference must be \[N >= 2, D\] observations, got shape \(1, 3\)"),
        (torch.tensor([[0.0, float("inf")], [1.0, 2.0]]), [0.1, 0.2], r"novelty: the reference observations must be finite"),
        (torch.zeros(4, 2), [0.3, 0.1], r"novelty gate: expected finite 0 <= low < high"),
    ],
)
def test_bad_detector_is_one_line_naming_it(reference, gate, message):
    with pytest.raises(ConfigError, match=message) as info:
        ObservationNovelty(reference, gate)
    assert "\n" not in str(info.value)


def test_calibration_takes_quantiles_of_the_leave_one_episode_out_distances():
    rng = np.random.default_rng(2)
    worlds, steps = 4, 7
    obs = rng.normal(size=(worlds, steps, 3))
    done = np.zeros((worlds, steps, 1), dtype=bool)
    for world, end in enumerate([3, 6, 1, 4]):  # a world's later steps belong to its next episode
        done[world, end] = True
    rollout = TensorDict(
        {"observation": torch.as_tensor(obs, dtype=torch.float32), "next": {"done": torch.as_tensor(done)}}, [worlds, steps]
    )
    fitted = calibrate_novelty(rollout, [0.25, 0.9])
    states = [(world, t) for world, end in enumerate([3, 6, 1, 4]) for t in range(end + 1)]
    x = np.array([obs[w, t] for w, t in states]).astype(np.float32).astype(np.float64)
    mean, std = x.mean(0), x.std(0, ddof=1)
    z = (x - mean) / std
    loo = np.array([min(np.sqrt(((z[i] - z[j]) ** 2).sum()) for j in range(len(states)) if states[j][0] != states[i][0])
                    for i in range(len(states))])
    np.testing.assert_allclose(fitted["novelty"]["gate"], np.quantile(loo, [0.25, 0.9]), rtol=1e-5)
    np.testing.assert_allclose(fitted["novelty"]["reference"].double().numpy(), x, rtol=1e-6, atol=1e-6)  # float32, standardised and back
    assert fitted["calibration"]["states"] == len(states)


def make_policy(novelty=None, reduce="none"):
    actor = EnsembleActor(FixedHead(LOCS, SCALES), len(LOCS))
    prior = ControlPrior(ConstantController(), sigma_d=SIGMA_D, sigma_model=0.0, num_samples=4, space="atanh_mean")
    return BCFPolicy(actor, prior, mode="bcf", fusion="product", policy_spread="mixture", share_reduce=reduce, novelty=novelty)


def test_share_moves_from_the_action_disagreement_to_the_product_as_the_observation_becomes_novel():
    # Three observations at standardised distances 0, 1.5 and 10 from the reference, gate [1, 2]: g = 0, 0.5, 1.
    reference = torch.zeros(2, 5)
    detector = ObservationNovelty(reference, [1.0, 2.0], mean=torch.zeros(5), std=torch.ones(5))
    obs = torch.zeros(3, 5)
    obs[1, 0], obs[2, 0] = 1.5, 10.0
    g = np.array([0.0, 0.5, 1.0])[:, None]
    mu, sd = np.array(LOCS), np.array(SCALES)
    # Familiar: the std over members of each member's mean executed action (Monte Carlo of tanh), against sigma_d.
    actions = np.tanh(mu[None] + sd[None] * np.random.default_rng(5).standard_normal((2_000_000, 1, 1)))
    disagreement = np.maximum(actions.mean(0).std(0), MIN_DISAGREEMENT) ** 2
    familiar = disagreement / (disagreement + SIGMA_D**2)
    # Novel: the product of the mixture's pre-squash Gaussian with the prior's (atanh of its action, sigma_d).
    mixture_loc, mixture_var = mu.mean(0), (sd**2).mean(0) + mu.var(0)
    product = mixture_var / (mixture_var + SIGMA_D**2)
    share = g * product + (1 - g) * familiar
    prior_u = np.arctanh(PRIOR_ACTION.double().numpy())
    action = np.tanh(mixture_loc + share * (prior_u - mixture_loc))
    td = TensorDict({"observation": obs, "sensors": {"x": torch.zeros(3, 2)}}, [3])
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        out = make_policy(detector)(td)
    # 2e-4: the Monte Carlo's error in the members' mean actions (2e6 samples, about 1e-4), as in test_share_gate.
    assert torch.allclose(out["prior_share"].double(), torch.as_tensor(share), atol=2e-4)
    assert torch.allclose(out["action"].double(), torch.as_tensor(action), atol=2e-4)


def test_novelty_needs_a_share_per_dimension():
    detector = ObservationNovelty(torch.zeros(2, 5), [1.0, 2.0], mean=torch.zeros(5), std=torch.ones(5))
    with pytest.raises(ConfigError, match=r"novelty: a novelty detector mixes per-dimension shares; share_reduce must be none, got 'pooled'"):
        make_policy(detector, reduce="pooled")
    with pytest.raises(ConfigError, match=r"deployment.novelty_gate: mixes per-dimension shares"):
        validate_deployment({"novelty_gate": [0.9, 0.99], "share_reduce": "max", "calibration_episodes": 2, "calibration_seed": 0})
    with pytest.raises(ConfigError, match=r"deployment.novelty_gate: quantiles must satisfy 0 <= q_low < q_high <= 1"):
        validate_deployment({"novelty_gate": [0.9, 1.5], "calibration_episodes": 2, "calibration_seed": 0})
