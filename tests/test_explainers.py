"""Batched explainers against Captum, and lambda(t) of Eq. 14."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from robustrl.attacks.explainers import (
    gauss_legendre,
    gradient,
    importance,
    integrated_gradients,
    make_explainer,
    minmax,
    smoothgrad,
    validate_mask,
)

captum_attr = pytest.importorskip("captum.attr")


P, Q, B = 13, 2, 8


@pytest.fixture
def net() -> nn.Module:
    torch.manual_seed(0)
    return nn.Sequential(nn.Linear(P, 32), nn.Tanh(), nn.Linear(32, Q), nn.Tanh())


@pytest.fixture
def x() -> torch.Tensor:
    return torch.randn(B, P, generator=torch.Generator().manual_seed(1))


def summed(net: nn.Module):
    """F wrapped for Captum: one scalar output per sample, the sum over outputs."""
    return lambda inp: net(inp).sum(-1, keepdim=True)


def test_gradient_matches_captum_saliency(net, x):
    ours = gradient(net, x)
    ref = captum_attr.Saliency(summed(net)).attribute(
        x.clone().requires_grad_(), target=0, abs=False
    )
    assert ours.shape == (B, P)
    torch.testing.assert_close(ours, ref, atol=1e-5, rtol=1e-4)
    assert (ours < 0).any(), "gradient must keep its sign"


def test_gradient_does_not_touch_parameter_grads(net, x):
    gradient(net, x)
    assert all(p.grad is None for p in net.parameters())


@pytest.mark.parametrize("steps", [1, 5, 16])
def test_integrated_gradients_matches_captum(net, x, steps):
    ours = integrated_gradients(net, x, steps=steps)
    ig = captum_attr.IntegratedGradients(summed(net))
    ref = ig.attribute(x.clone(), baselines=torch.zeros_like(x), target=0, n_steps=steps)
    torch.testing.assert_close(ours, ref, atol=1e-4, rtol=1e-4)


def test_integrated_gradients_completeness_and_baseline(net, x):
    # Gauss-Legendre with 16 nodes is near exact: attributions sum to F(x) - F(baseline).
    base = torch.full_like(x, 0.3)
    ours = integrated_gradients(net, x, baseline=base, steps=16)
    delta = net(x).sum(-1) - net(base).sum(-1)
    torch.testing.assert_close(ours.sum(-1), delta, atol=1e-4, rtol=1e-4)
    ref = captum_attr.IntegratedGradients(summed(net)).attribute(
        x.clone(), baselines=base, target=0, n_steps=16
    )
    torch.testing.assert_close(ours, ref, atol=1e-4, rtol=1e-4)


def test_gauss_legendre_matches_captum_builders():
    from captum.attr._utils.approximation_methods import approximation_parameters

    sizes_fn, alphas_fn = approximation_parameters("gausslegendre")
    sizes, alphas = gauss_legendre(16)
    assert sizes == sizes_fn(16) and alphas == alphas_fn(16)


def test_smoothgrad_matches_captum_noise_tunnel(net, x):
    samples, sigma = 16, 0.1
    torch.manual_seed(123)
    nt = captum_attr.NoiseTunnel(captum_attr.Saliency(summed(net)))
    ref = nt.attribute(
        x.clone(), nt_type="smoothgrad", nt_samples=samples, stdevs=sigma, target=0, abs=False
    )
    # Captum draws torch.normal(0, sigma expanded to (B * samples, p)) with row b * samples + s
    # the noise of sample s of input b; draw it again from the same seed and lay it out as
    # (samples, B, p).
    torch.manual_seed(123)
    drawn = torch.normal(0, torch.tensor(sigma).repeat((B * samples, P)))
    noise = drawn.view(B, samples, P).transpose(0, 1)
    ours = smoothgrad(net, x, samples=samples, sigma=sigma, noise=noise)
    torch.testing.assert_close(ours, ref, atol=1e-4, rtol=1e-4)


def test_smoothgrad_generator_is_reproducible(net, x):
    a = smoothgrad(net, x, 8, 0.2, generator=torch.Generator().manual_seed(5))
    b = smoothgrad(net, x, 8, 0.2, generator=torch.Generator().manual_seed(5))
    c = smoothgrad(net, x, 8, 0.2, generator=torch.Generator().manual_seed(6))
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert not torch.allclose(a, c)
    with pytest.raises(ValueError, match="noise must have shape"):
        smoothgrad(net, x, 8, 0.2, noise=torch.zeros(7, B, P))


def test_explainer_dispatch(net, x):
    for name, expected in [
        ("gradient", gradient(net, x)),
        ("integrated_gradients", integrated_gradients(net, x, steps=4)),
    ]:
        explainer = make_explainer(name, ig_steps=4)
        torch.testing.assert_close(explainer.attribution(net, x), expected)
    sg = make_explainer("smoothgrad", smoothgrad_samples=4, smoothgrad_sigma=0.1, seed=3)
    expected = smoothgrad(net, x, 4, 0.1, generator=torch.Generator().manual_seed(3))
    torch.testing.assert_close(sg.attribution(net, x), expected)
    assert make_explainer("random").attribution(net, x) is None
    assert make_explainer("constant").attribution(net, x) is None
    with pytest.raises(ValueError, match="unknown explainer"):
        make_explainer("lime")


# -- lambda(t), Eq. 14 ------------------------------------------------------------------------

MASK = torch.zeros(P, dtype=torch.bool)
MASK[9:13] = True  # the adversary's features


@pytest.mark.parametrize("name", ["gradient", "integrated_gradients", "smoothgrad"])
def test_weights_span_unit_interval(net, x, name):
    explainer = make_explainer(name, ig_steps=8, smoothgrad_samples=8)
    result = importance(net, x, MASK, explainer)
    lam = result.weights
    assert lam.shape == (B,) and not lam.requires_grad
    assert float(lam.min()) == 0.0 and float(lam.max()) == 1.0
    torch.testing.assert_close(result.raw, 1 / (1 + result.score))
    stats = result.stats()
    assert set(stats) >= {"lambda_mean", "lambda_std", "lambda_min", "lambda_max"}
    assert stats["lambda_min"] == 0.0 and stats["importance_min"] >= 0.0


def test_weights_follow_eq14_by_hand():
    torch.manual_seed(0)
    lin = nn.Linear(P, Q)
    x = torch.randn(B, P)
    g = lin.weight.sum(0).abs().expand(B, P)  # d sum_j F_j / dx for a linear F
    g_norm = g / g.max(-1, keepdim=True).values
    score = (lin(x) - lin(x * (g_norm * MASK))).abs().max(-1).values
    raw = 1 / (1 + score)
    expected = (raw - raw.min()) / (raw.max() - raw.min())
    result = importance(lin, x, MASK.numpy(), make_explainer("gradient"))
    torch.testing.assert_close(result.score, score.detach())
    torch.testing.assert_close(result.weights, expected.detach())


def test_only_masked_features_read_gives_zero_importance():
    # F reads only feature 10, which the adversary controls: g~ is its indicator, so
    # x * (g~ * M) keeps x_10 and F is unchanged -> I = 0 for every sample whatever the
    # other (unmasked) features hold, and the degenerate batch gets lambda = 1.
    torch.manual_seed(0)
    inner = nn.Sequential(nn.Linear(1, 16), nn.Tanh(), nn.Linear(16, Q))

    def f(inp: torch.Tensor) -> torch.Tensor:
        return inner(inp[:, 10:11])

    x = torch.randn(B, P) * 3
    for name in ["gradient", "integrated_gradients", "smoothgrad"]:
        result = importance(f, x, MASK, make_explainer(name, ig_steps=4, smoothgrad_samples=4))
        assert torch.all(result.score == 0)
        assert torch.all(result.weights == 1.0)


def test_features_outside_mask_are_zeroed():
    # F reads only unmasked feature 0: its attribution on the masked features is zero, so F is
    # compared with F at the origin, I = |F(x) - F(0)|.
    torch.manual_seed(0)
    inner = nn.Sequential(nn.Linear(1, 16), nn.Tanh(), nn.Linear(16, Q))

    def f(inp: torch.Tensor) -> torch.Tensor:
        return inner(inp[:, :1])

    x = torch.randn(B, P)
    result = importance(f, x, MASK, make_explainer("gradient"))
    expected = (f(x) - f(torch.zeros_like(x))).abs().max(-1).values
    torch.testing.assert_close(result.score, expected.detach())


def test_constant_and_random_ablations(net, x):
    const = importance(net, x, MASK, make_explainer("constant", lambda_constant=0.3)).weights
    torch.testing.assert_close(const, torch.full((B,), 0.3))
    a = importance(net, x, MASK, make_explainer("random", seed=7)).weights
    b = importance(net, x, MASK, make_explainer("random", seed=7)).weights
    c = importance(net, x, MASK, make_explainer("random", seed=8)).weights
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert not torch.equal(a, c)
    assert float(a.min()) >= 0.0 and float(a.max()) <= 1.0
    # The ablations never call the network and accept an empty mask.
    empty = torch.zeros(P, dtype=torch.bool)
    for name in ["random", "constant"]:
        assert importance(None, x, empty, make_explainer(name)).weights.shape == (B,)


def test_random_state_round_trip(x):
    explainer = make_explainer("random", seed=1)
    state = explainer.state_dict()
    first = importance(None, x, MASK, explainer).weights
    explainer.load_state_dict(state)
    torch.testing.assert_close(importance(None, x, MASK, explainer).weights, first)


def test_mask_errors(net, x):
    empty = torch.zeros(P, dtype=torch.bool)
    for name in ["gradient", "integrated_gradients", "smoothgrad"]:
        with pytest.raises(ValueError, match="selects none"):
            importance(net, x, empty, make_explainer(name))
    with pytest.raises(ValueError, match="13 features"):
        importance(net, x, torch.ones(P + 1, dtype=torch.bool), make_explainer("gradient"))
    with pytest.raises(ValueError, match="13 features"):
        validate_mask([True, False], P, "constant")


def test_minmax_degenerate_batch():
    assert torch.equal(minmax(torch.tensor([0.4, 0.4, 0.4])), torch.ones(3))
    assert torch.equal(minmax(torch.tensor([0.7])), torch.ones(1))
    torch.testing.assert_close(minmax(torch.tensor([0.2, 0.6, 1.0])), torch.tensor([0, 0.5, 1]))


def test_discrete_explain_logits(x):
    # With probabilities as F, the attribution of their sum is zero; explain= takes the logits.
    torch.manual_seed(0)
    logits = nn.Sequential(nn.Linear(P, 16), nn.Tanh(), nn.Linear(16, 3))

    def probs(inp):
        return logits(inp).softmax(-1)

    assert gradient(probs, x).abs().max() < 1e-6
    result = importance(probs, x, MASK, make_explainer("gradient"), explain=logits)
    assert float(result.weights.min()) == 0.0 and float(result.weights.max()) == 1.0


def test_smoothgrad_per_feature_sigma(net, x):
    scale = torch.linspace(0.5, 2.0, P)
    ours = smoothgrad(net, x, 4, 0.1 * scale, generator=torch.Generator().manual_seed(2))
    noise = torch.randn(4, B, P, generator=torch.Generator().manual_seed(2)) * (0.1 * scale)
    torch.testing.assert_close(ours, smoothgrad(net, x, 4, noise=noise))
    explainer = make_explainer("smoothgrad", smoothgrad_samples=4, smoothgrad_sigma=0.1, seed=2)
    torch.testing.assert_close(explainer.attribution(net, x, noise_scale=scale), ours)
