"""Vectorised ensemble layers against per-member computations."""

import torch
from tensordict.nn import NormalParamExtractor
from torch import nn

from bcf_trl.ensemble import (
    EnsembleActor,
    EnsembleLinear,
    EnsembleMLP,
    GaussianParamExtractor,
    RandomizedPriorMLP,
    make_actor_network,
)


def test_ensemble_linear_equals_each_members_affine_map():
    layer = EnsembleLinear(4, 5, 3)
    x = torch.randn(4, 2, 7, 5)
    out = layer(x)
    for m in range(4):
        expected = nn.functional.linear(x[m], layer.weight[m].T, layer.bias[m, 0])
        torch.testing.assert_close(out[m], expected)


def test_ensemble_actor_mixture_equals_members_evaluated_one_by_one():
    torch.manual_seed(0)
    members = 5
    net = make_actor_network(members, 19, 2, (32, 32))
    actor = EnsembleActor(net, members)
    from tensordict import TensorDict

    obs = torch.randn(3, 19)
    td = actor(TensorDict({"observation": obs}, [3]))
    layers = [m for m in net.modules() if isinstance(m, EnsembleLinear)]
    locs, scales = [], []
    for m in range(members):
        x = obs
        for i, layer in enumerate(layers):
            x = x @ layer.weight[m] + layer.bias[m, 0]
            x = torch.relu(x) if i < len(layers) - 1 else x
        loc, raw = x.chunk(2, -1)
        locs.append(loc)
        # TorchRL's NormalParamExtractor: softplus shifted to give 1 at 0, floored at 0.01.
        scales.append(nn.functional.softplus(raw + torch.log(torch.expm1(torch.tensor(0.99)))) + 0.01)
    locs, scales = torch.stack(locs, 1), torch.stack(scales, 1)  # [3, M, 2]
    torch.testing.assert_close(td["ensemble_loc"], locs, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(td["ensemble_scale"], scales, rtol=1e-5, atol=1e-6)
    mean = locs.mean(1)
    var = (scales**2 + locs**2).mean(1) - mean**2  # the textbook form, fine in float32 at these magnitudes
    torch.testing.assert_close(td["policy_loc"], mean, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(td["policy_scale"], var.sqrt(), rtol=1e-4, atol=1e-5)


def test_randomized_prior_functions_are_fixed_and_separate_members():
    torch.manual_seed(0)
    trainable = EnsembleMLP(3, 4, 2, (8,))
    with torch.no_grad():
        for p in trainable.parameters():
            p.zero_()  # every member identical: only the prior functions tell them apart
    net = RandomizedPriorMLP(trainable, EnsembleMLP(3, 4, 2, (8,)), prior_scale=1.0)
    assert all(name.startswith("trainable.") for name, _ in net.named_parameters())
    x = torch.randn(4).expand(3, 1, 4)
    out = net(x)
    assert not torch.allclose(out[0], out[1])  # members disagree although their trainable parts agree
    out.sum().backward()
    assert all(p.grad is not None for p in net.trainable.parameters())
    assert all(not b.requires_grad for b in net.prior.buffers())


def test_gaussian_head_is_torchrls_normal_param_extractor_bit_for_bit():
    torch.manual_seed(0)
    # Wide enough to reach the softplus threshold and the 1e-4 floor.
    x = (torch.randn(20000, 6) * 30).requires_grad_()
    stock, ours = NormalParamExtractor(), GaussianParamExtractor()
    (loc_a, scale_a), (loc_b, scale_b) = stock(x), ours(x)
    assert torch.equal(loc_a, loc_b) and torch.equal(scale_a, scale_b)
    assert scale_b.min() >= 1e-4
    weights = torch.randn(20000, 3)
    grad_a = torch.autograd.grad(((loc_a + scale_a) * weights).sum(), x)[0]
    grad_b = torch.autograd.grad(((loc_b + scale_b) * weights).sum(), x)[0]
    assert torch.equal(grad_a, grad_b)
    x64 = torch.randn(100, 4, dtype=torch.float64)
    assert torch.equal(stock(x64)[1], ours(x64)[1]) and ours(x64)[1].dtype == torch.float64


def test_ensemble_actor_flags_only_the_samples_with_a_non_finite_member():
    torch.manual_seed(0)
    members = 4
    net = make_actor_network(members, 5, 2, hidden=(16,))
    actor = EnsembleActor(net, members)
    obs = torch.randn(3, 5)
    obs[1, 0] = float("nan")
    out = actor.gaussians(obs)
    assert out.finite.squeeze(-1).tolist() == [True, False, True] and out.all_finite is False
    clean = actor.gaussians(obs[[0, 2]])
    assert clean.all_finite is True
    # The finite samples' mixture is untouched by the broken one.
    torch.testing.assert_close(out.policy_loc[[0, 2]], clean.policy_loc)
    torch.testing.assert_close(out.policy_scale[[0, 2]], clean.policy_scale)
    assert torch.isfinite(out.policy_loc).all() and torch.isfinite(out.policy_scale).all()
