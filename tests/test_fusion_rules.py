"""BCF's fusion rules (product, blend) and policy spreads (mixture, disagreement), against float64 computations
written here from the definitions, and the blend's exploration distribution against a Monte Carlo of its
definition."""

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from bcf_trl.core.exceptions import ConfigError
from bcf_trl.modules.ensemble import EnsembleActor
from bcf_trl.modules.fusion import blend_actions
from bcf_trl.modules.policy import BCFPolicy
from bcf_trl.priors import ControlPrior
from test_bcf_policy import PRIOR_ACTION, ConstantController, FixedHead

SIGMA_D = 0.5
# The prior's action as float64 numbers, for the reference computations.
PRIOR = PRIOR_ACTION.double().numpy()


# A confident, wrong member set: means deep in tanh's saturation, small own std, some disagreement.
LOCS = [[5.0, -4.0], [4.0, -5.5], [6.0, -3.0]]
SCALES = [[0.3, 0.2], [0.4, 0.3], [0.2, 0.5]]


def make_policy(fusion, spread="mixture", reduce="none"):
    actor = EnsembleActor(FixedHead(LOCS, SCALES), len(LOCS))
    prior = ControlPrior(ConstantController(), sigma_d=SIGMA_D, sigma_model=0.0, num_samples=4, space="atanh_mean")
    return BCFPolicy(actor, prior, mode="bcf", fusion=fusion, policy_spread=spread, share_reduce=reduce)


def observation(batch=4):
    return TensorDict({"observation": torch.randn(batch, 5), "sensors": {"x": torch.randn(batch, 2)}}, [batch])


def member_action_moments(mu, sd, draws=400_000):
    """E[tanh(u_m)] and Var[tanh(u_m)] per member and dimension, by float64 Monte Carlo."""
    rng = np.random.default_rng(2)
    z = rng.standard_normal((draws, 1, 1))
    actions = np.tanh(mu[None] + sd[None] * z)
    return actions.mean(0), actions.var(0)


def reference(spread, reduce="none"):
    """The prior's share and the two rules' deterministic actions, in float64 from the definitions."""
    mu = np.array(LOCS, dtype=np.float64)
    sd = np.array(SCALES, dtype=np.float64)
    mean = mu.mean(0)
    disagreement = np.sqrt(((mu - mean) ** 2).mean(0))
    prior_loc = np.arctanh(PRIOR)  # atanh_mean: the std is sigma_d as is
    if spread in ("action_disagreement", "action_mixture"):
        means, variances = member_action_moments(mu, sd)
        policy_var = means.var(0)
        if spread == "action_mixture":
            # The law of total variance over members, on the executed action.
            policy_var = policy_var + variances.mean(0)
    else:
        policy_std = np.sqrt((sd**2).mean(0) + disagreement**2) if spread == "mixture" else disagreement
        policy_var = policy_std**2
    share = policy_var / (policy_var + SIGMA_D**2)
    if reduce == "pooled":
        # The share of the product of two isotropic Gaussians, each expert's variance its average over dimensions.
        share = np.full_like(share, policy_var.mean() / (policy_var.mean() + SIGMA_D**2))
    elif reduce != "none":
        share = np.full_like(share, share.max() if reduce == "max" else share.mean())
    product = np.tanh(mean + share * (prior_loc - mean))
    blend = share * PRIOR + (1 - share) * np.tanh(mean)
    return share, product, blend


@pytest.mark.parametrize("reduce", ["none", "max", "mean", "pooled"])
@pytest.mark.parametrize("spread", ["mixture", "disagreement", "action_disagreement", "action_mixture"])
@pytest.mark.parametrize("fusion", ["product", "blend"])
def test_deterministic_action_matches_the_definition(fusion, spread, reduce):
    # The product's fused mean mu + share * (mu_prior - mu) is the precision-weighted mean of the two
    # Gaussians when the share is the product's own (reduce none, a pre-squash spread).
    share, product, blend = reference(spread, reduce)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td = make_policy(fusion, spread, reduce)(observation())
    expected = product if fusion == "product" else blend
    tolerance = 2e-4 if spread.startswith("action_") else 1e-5  # the Monte Carlo's error
    assert torch.allclose(td["prior_share"].double(), torch.as_tensor(share).expand(4, 2), atol=tolerance)
    assert torch.allclose(td["action"].double(), torch.as_tensor(expected).expand(4, 2), atol=tolerance)


# An untrained member set: means near 0 that agree, each member exploring with a pre-squash std near 1.
UNTRAINED_LOCS = [[0.05, -0.1], [-0.05, 0.0], [0.0, 0.1]]
UNTRAINED_SCALES = [[1.0, 0.8], [0.9, 1.1], [1.2, 1.0]]


@pytest.mark.parametrize("spread", ["action_disagreement", "action_mixture"])
def test_action_mixture_reads_an_exploring_ensemble_as_unsure(spread):
    # The predictive variance of the executed action (law of total variance over members) against a
    # float64 Monte Carlo of each member's tanh-Gaussian: the members' own exploration counts, so an
    # untrained ensemble leaves the prior most of the say, where their agreement alone would not.
    rng = np.random.default_rng(3)
    mu, sd = np.array(UNTRAINED_LOCS), np.array(UNTRAINED_SCALES)
    actions = np.tanh(mu[None] + sd[None] * rng.standard_normal((400_000, 1, 1)))
    policy_var = actions.mean(0).var(0) + (actions.var(0).mean(0) if spread == "action_mixture" else 0.0)
    share = policy_var / (policy_var + SIGMA_D**2)
    actor = EnsembleActor(FixedHead(UNTRAINED_LOCS, UNTRAINED_SCALES), len(UNTRAINED_LOCS))
    prior = ControlPrior(ConstantController(), sigma_d=SIGMA_D, sigma_model=0.0, num_samples=4, space="atanh_mean")
    policy = BCFPolicy(actor, prior, mode="bcf", fusion="blend", policy_spread=spread)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td = policy(observation())
    assert torch.allclose(td["prior_share"].double(), torch.as_tensor(share).expand(4, 2), atol=2e-4)
    if spread == "action_mixture":
        assert bool((td["prior_share"] > 0.5).all())
    else:
        assert bool((td["prior_share"] < 0.05).all())


def test_blend_bounds_a_confident_wrong_policy_where_the_product_does_not():
    # The members' means sit at |u| >= 3: at the same prior share the product's fused mean still
    # saturates, the blend moves at most (1 - share) of the way from the prior's action.
    share, product, blend = reference("mixture")
    assert np.all(np.abs(blend - PRIOR) <= (1 - share) * 2 + 1e-9)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        product_action = make_policy("product")(observation())["action"][0]
        blend_action = make_policy("blend")(observation())["action"][0]
    prior = PRIOR_ACTION
    assert bool(((blend_action - prior).abs() < (product_action - prior).abs()).all())


def test_blend_exploration_matches_a_monte_carlo_of_its_definition():
    # Under exploration the blend mixes one sample of each expert: tanh(u), u ~ N(mu_pi, sigma_pi^2), and the
    # prior's action plus N(0, sigma_d^2) noise, clipped. Its mean and std against 200k float64 draws.
    torch.manual_seed(0)
    policy = make_policy("blend")
    batch = 20000
    with set_exploration_type(ExplorationType.RANDOM):
        actions = torch.cat([policy(observation(batch))["action"] for _ in range(10)]).double()
    share, _, _ = reference("mixture")
    mu = np.array(LOCS, dtype=np.float64)
    sd = np.array(SCALES, dtype=np.float64)
    mean = mu.mean(0)
    mixture_std = np.sqrt((sd**2).mean(0) + ((mu - mean) ** 2).mean(0))
    rng = np.random.default_rng(1)
    n = 200000
    policy_samples = np.tanh(mean + mixture_std * rng.standard_normal((n, 2)))
    prior_samples = np.clip(PRIOR + SIGMA_D * rng.standard_normal((n, 2)), -1, 1)
    mc = share * prior_samples + (1 - share) * policy_samples
    assert np.allclose(actions.mean(0).numpy(), mc.mean(0), atol=0.01)
    assert np.allclose(actions.std(0).numpy(), mc.std(0), atol=0.01)
    assert bool((actions.abs() <= 1).all())


def test_blend_ignores_a_broken_expert():
    assert torch.equal(blend_actions(torch.tensor([float("nan")]), torch.tensor([0.2]), torch.tensor([1.0])), torch.tensor([0.2]))
    assert torch.equal(blend_actions(torch.tensor([0.4]), torch.tensor([float("nan")]), torch.tensor([0.0])), torch.tensor([0.4]))


def test_unknown_rule_and_spread_are_refused():
    with pytest.raises(ConfigError, match="fusion: expected one of"):
        make_policy("sum")
    with pytest.raises(ConfigError, match="policy_spread: expected one of"):
        make_policy("blend", "own")
    with pytest.raises(ConfigError, match="share_reduce: expected one of"):
        make_policy("product", "mixture", "median")


def test_pooled_share_is_refused_with_a_gate():
    actor = EnsembleActor(FixedHead(LOCS, SCALES), len(LOCS))
    prior = ControlPrior(ConstantController(), sigma_d=SIGMA_D, sigma_model=0.0, num_samples=4, space="atanh_mean")
    with pytest.raises(ConfigError, match="share_reduce: 'pooled'"):
        BCFPolicy(actor, prior, fusion="blend", policy_spread="action_disagreement", share_reduce="pooled", share_gate=(0.1, 0.2))


def test_blend_with_a_broken_ensemble_executes_the_prior():
    policy = make_policy("blend")
    policy.ensemble_actor.actor_network.locs[0, 0] = float("nan")
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td = policy(observation())
    assert bool(td["fallback"].all())
    assert torch.allclose(td["action"], PRIOR_ACTION.expand(4, 2), atol=1e-6)
    assert math.isfinite(float(td["action"].abs().max()))


def test_task_share_is_refused_for_a_controller_without_task_weights():
    actor = EnsembleActor(FixedHead(LOCS, SCALES), len(LOCS))
    prior = ControlPrior(ConstantController(), sigma_d=SIGMA_D, sigma_model=0.0, num_samples=4, space="atanh_mean")
    with pytest.raises(ConfigError, match="share_reduce: 'task' needs a controller"):
        BCFPolicy(actor, prior, share_reduce="task")


@pytest.mark.parametrize("gate", [(0.01, 0.02), (0.2, 0.4), (5.0, 6.0)])
@pytest.mark.parametrize("reduce", ["none", "pooled"])
@pytest.mark.parametrize("fusion", ["product", "blend"])
def test_ood_gate_floors_the_share_at_the_gate_of_the_largest_action_disagreement(gate, reduce, fusion):
    # The floor from its definition: a piecewise-linear gate on the largest dimension's std over members of
    # E[tanh(u_m)] (float64 Monte Carlo), and the product's fused mean u + s (p - u) (the blend's
    # s * a_prior + (1 - s) * tanh(u)) with s = max(share, floor).
    share, _, _ = reference("mixture", reduce)
    mu = np.array(LOCS, dtype=np.float64)
    means, _ = member_action_moments(mu, np.array(SCALES, dtype=np.float64))
    disagreement = np.sqrt(means.var(0)).max()
    floor = np.clip((disagreement - gate[0]) / (gate[1] - gate[0]), 0.0, 1.0)
    share = np.maximum(share, floor)
    mean = mu.mean(0)
    if fusion == "product":
        expected = np.tanh(mean + share * (np.arctanh(PRIOR) - mean))
    else:
        expected = share * PRIOR + (1 - share) * np.tanh(mean)
    actor = EnsembleActor(FixedHead(LOCS, SCALES), len(LOCS))
    prior = ControlPrior(ConstantController(), sigma_d=SIGMA_D, sigma_model=0.0, num_samples=4, space="atanh_mean")
    policy = BCFPolicy(actor, prior, fusion=fusion, share_reduce=reduce, ood_gate=gate)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td = policy(observation())
    assert torch.allclose(td["prior_share"].double(), torch.as_tensor(share).expand(4, 2), atol=2e-4)
    assert torch.allclose(td["action"].double(), torch.as_tensor(expected).expand(4, 2), atol=2e-4)


def test_bad_ood_gate_is_one_line_naming_it():
    actor = EnsembleActor(FixedHead(LOCS, SCALES), len(LOCS))
    prior = ControlPrior(ConstantController(), sigma_d=SIGMA_D, sigma_model=0.0, num_samples=4, space="atanh_mean")
    with pytest.raises(ConfigError, match="^ood_gate"):
        BCFPolicy(actor, prior, ood_gate=(0.3, 0.1))
