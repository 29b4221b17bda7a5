"""Vectorised ensemble layers against per-member computations."""

import torch
from torch import nn

from bcf_trl.ensemble import EnsembleActor, EnsembleLinear, EnsembleMLP, RandomizedPriorMLP, make_actor_network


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
