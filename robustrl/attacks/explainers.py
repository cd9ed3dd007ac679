"""Batched attributions of a network F: R^p -> R^q and the guided attack's weights (Eq. 14).

The attribution of sample b is taken of the sum of F's outputs, g_b = d(sum_j F_j(x_b)) / d x_b:
the paper sums the rows of the Jacobian over the outputs (Wu et al. 2021, Sec. 5.4). Every
explainer here makes one autograd call for the whole batch: integrated gradients stacks its B *
steps quadrature points into one batch, SmoothGrad its B * samples noisy copies. ``f`` must treat
the rows of its input independently (an MLP does; batch normalization in training mode would
not), since the gradient of the batch sum is then the per-sample gradient.

Captum's ``Saliency(abs=False)``, ``IntegratedGradients`` (method ``gausslegendre``) and
``NoiseTunnel(nt_type="smoothgrad")`` are the references the tests compare against.

:func:`importance` computes lambda(t) of Eq. 14 (Wu et al. 2021) as follows::

    g~ = |g| / max_i |g_i|              (per sample; a zero attribution stays zero)
    I  = || F(x) - F(x * (g~ * M)) ||_inf
    lambda = 1 / (1 + I), then min-max normalized to [0, 1] over the batch

Note that ``x * (g~ * M)`` zeroes every feature outside the mask M and scales the masked ones
by their normalized importance; F is then compared at that point and at x.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import Tensor

EXPLAINERS: tuple[str, ...] = (
    "gradient",
    "integrated_gradients",
    "smoothgrad",
    "random",
    "constant",
)
#: Explainers that call the network; they need a mask with at least one True entry.
ATTRIBUTION_EXPLAINERS: tuple[str, ...] = ("gradient", "integrated_gradients", "smoothgrad")

#: Batches whose raw lambdas span no more than this are degenerate (see :func:`importance`).
DEGENERATE_SPAN = 1e-6

Network = Callable[[Tensor], Tensor]


def _check_input(x: Tensor) -> None:
    if x.dim() != 2:
        raise ValueError(f"explainers take a batch of shape (B, p), got {tuple(x.shape)}")


def _output_sum_grad(f: Network, x: Tensor) -> Tensor:
    """d(sum over rows and outputs of f(x)) / dx: the per-row gradient of sum_j f_j."""
    with torch.enable_grad():
        x = x.detach().requires_grad_(True)
        out = f(x)
        (grad,) = torch.autograd.grad(out.sum(), x)
    return grad


def gradient(f: Network, x: Tensor) -> Tensor:
    """Vanilla saliency (B, p): d sum_j f_j(x_b) / d x_b, signed (the caller takes abs)."""
    _check_input(x)
    return _output_sum_grad(f, x)


def gauss_legendre(steps: int) -> tuple[list[float], list[float]]:
    """Captum's ``gausslegendre`` quadrature on [0, 1]: (step sizes, alphas).

    The same formulas as ``captum.attr._utils.approximation_methods.gauss_legendre_builders``:
    numpy's Gauss-Legendre nodes and weights on [-1, 1], rescaled to [0, 1].
    """
    if steps < 1:
        raise ValueError(f"integrated gradients needs at least one step, got {steps}")
    nodes, weights = np.polynomial.legendre.leggauss(steps)
    return (0.5 * weights).tolist(), (0.5 * (1 + nodes)).tolist()


def integrated_gradients(
    f: Network, x: Tensor, baseline: Tensor | None = None, steps: int = 16
) -> Tensor:
    """Integrated gradients (B, p) from ``baseline`` (default zeros) to x, times (x - baseline).

    Computed as Captum's ``IntegratedGradients`` does with its default ``gausslegendre``
    method: the path points baseline + alpha_k (x - baseline) for all k are stacked into one
    batch of steps * B rows (step-major, as Captum concatenates them), their gradients are
    weighted by the float32 step sizes and summed over k.
    """
    _check_input(x)
    x = x.detach()
    base = torch.zeros_like(x) if baseline is None else baseline.detach().expand_as(x)
    step_sizes, alphas = gauss_legendre(steps)
    alpha = torch.tensor(alphas, dtype=x.dtype, device=x.device).view(steps, 1, 1)
    path = (base + alpha * (x - base)).reshape(steps * x.shape[0], x.shape[1])
    grads = _output_sum_grad(f, path).view(steps, *x.shape)
    weights = torch.tensor(step_sizes, dtype=torch.float32, device=x.device).view(steps, 1, 1)
    total = (grads * weights.to(grads.dtype)).sum(0)
    return total * (x - base)


def smoothgrad(
    f: Network,
    x: Tensor,
    samples: int = 16,
    sigma: float | Tensor = 0.1,
    generator: torch.Generator | None = None,
    noise: Tensor | None = None,
) -> Tensor:
    """SmoothGrad (B, p): the mean signed gradient at x + noise over ``samples`` noisy copies.

    The noise is N(0, sigma^2) in x's units (like Captum NoiseTunnel's ``stdevs``), drawn on
    the CPU from ``generator`` (the global generator when None) and moved to x's device, or
    given as ``noise`` of shape (samples, B, p). All copies go through f in one batch.
    ``sigma`` may be a (p,) tensor, one standard deviation per feature: sigma times the
    input normalizer's std gives noise "in normalized units".

    Captum's NoiseTunnel lays its noisy batch out sample-minor: row b * samples + s is x_b plus
    the noise it drew as one (B * samples, p) tensor; ``noise[s, b]`` here is that row, so
    ``captum_noise.view(B, samples, p).transpose(0, 1)`` reproduces Captum's result.
    """
    _check_input(x)
    x = x.detach()
    shape = (samples, *x.shape)
    if noise is None:
        if samples < 1:
            raise ValueError(f"smoothgrad needs at least one sample, got {samples}")
        noise = torch.randn(shape, generator=generator, dtype=x.dtype).to(x.device)
        noise = noise * (sigma.to(x.device, x.dtype) if isinstance(sigma, Tensor) else sigma)
    elif tuple(noise.shape) != shape:
        raise ValueError(f"noise must have shape {shape}, got {tuple(noise.shape)}")
    noisy = (x.unsqueeze(0) + noise.to(x.device, x.dtype)).reshape(-1, x.shape[1])
    grads = _output_sum_grad(f, noisy).view(shape)
    return grads.mean(0)


@dataclass
class Explainer:
    """An explainer chosen by name, with its hyperparameters and (seeded) random state.

    ``attribution(f, x)`` returns the signed attribution (B, p), or None for the ``random`` and
    ``constant`` ablations, which never call the network. The generator (SmoothGrad's noise,
    the ``random`` ablation's draws) is seeded from ``seed`` and checkpointed by
    :meth:`state_dict`.
    """

    name: str
    ig_steps: int = 16
    smoothgrad_samples: int = 16
    smoothgrad_sigma: float = 0.1
    lambda_constant: float = 0.5
    seed: int = 0
    generator: torch.Generator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.name not in EXPLAINERS:
            raise ValueError(f"unknown explainer {self.name!r}; choose one of {EXPLAINERS}")
        if not 0.0 <= self.lambda_constant <= 1.0:
            raise ValueError(f"lambda_constant must lie in [0, 1], got {self.lambda_constant}")
        self.generator = torch.Generator().manual_seed(self.seed)

    @property
    def needs_attribution(self) -> bool:
        """True when lambda depends on the network (and so on the mask)."""
        return self.name in ATTRIBUTION_EXPLAINERS

    def attribution(
        self, f: Network, x: Tensor, noise_scale: Tensor | None = None
    ) -> Tensor | None:
        """The signed attribution of sum_j f_j at x (B, p); None for the ablations.

        ``noise_scale`` (p,), SmoothGrad only, multiplies ``smoothgrad_sigma`` per feature
        (pass the input normalizer's std for noise in normalized units).
        """
        if self.name == "gradient":
            return gradient(f, x)
        if self.name == "integrated_gradients":
            return integrated_gradients(f, x, steps=self.ig_steps)
        if self.name == "smoothgrad":
            sigma: float | Tensor = self.smoothgrad_sigma
            if noise_scale is not None:
                sigma = self.smoothgrad_sigma * noise_scale
            return smoothgrad(f, x, self.smoothgrad_samples, sigma, generator=self.generator)
        return None

    def state_dict(self) -> dict[str, Any]:
        """The random state, for checkpoints (a tensor)."""
        return {"generator": self.generator.get_state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned."""
        self.generator.set_state(state["generator"])


def make_explainer(
    name: str,
    *,
    ig_steps: int = 16,
    smoothgrad_samples: int = 16,
    smoothgrad_sigma: float = 0.1,
    lambda_constant: float = 0.5,
    seed: int = 0,
) -> Explainer:
    """The explainer ``name`` (gradient, integrated_gradients, smoothgrad, random, constant)."""
    return Explainer(
        name,
        ig_steps=ig_steps,
        smoothgrad_samples=smoothgrad_samples,
        smoothgrad_sigma=smoothgrad_sigma,
        lambda_constant=lambda_constant,
        seed=seed,
    )


def validate_mask(mask: Tensor | np.ndarray | list[bool], size: int, explainer: str) -> Tensor:
    """The feature mask M as a bool tensor of length ``size``; ValueError when it is unusable.

    Its length must be the observation size; an explainer that calls the network also needs at
    least one True entry (with none, every lambda would be the same and the attack unguided).
    """
    mask_t = torch.as_tensor(mask)
    if mask_t.dim() != 1 or mask_t.numel() != size:
        raise ValueError(
            f"the feature mask has shape {tuple(mask_t.shape)}, but the observation has "
            f"{size} features"
        )
    mask_t = mask_t.to(torch.bool)
    if explainer in ATTRIBUTION_EXPLAINERS and not bool(mask_t.any()):
        raise ValueError(
            f"the {explainer!r} explainer needs a feature mask with at least one feature the "
            "adversary controls, and this mask selects none"
        )
    return mask_t


@dataclass(frozen=True)
class Importance:
    """lambda(t) of a batch and what it was computed from (all detached).

    ``weights`` is lambda (B,) in [0, 1], as the loss uses it; ``raw`` is 1 / (1 + I) before
    min-max normalization (equal to ``weights`` for the ablations); ``score`` is I (None for
    the ablations).
    """

    weights: Tensor
    raw: Tensor
    score: Tensor | None = None

    def stats(self, prefix: str = "lambda") -> dict[str, float]:
        """Mean, std, min and max of ``weights`` (and of I, when there is one), for logging."""
        out = _stats(self.weights, prefix)
        if self.score is not None:
            out.update(_stats(self.score, "importance"))
        return out


def _stats(values: Tensor, prefix: str) -> dict[str, float]:
    v = values.detach().double()
    if v.numel() == 0:
        return {f"{prefix}_{k}": float("nan") for k in ("mean", "std", "min", "max")}
    std = float(v.std(unbiased=False))
    return {
        f"{prefix}_mean": float(v.mean()),
        f"{prefix}_std": std,
        f"{prefix}_min": float(v.min()),
        f"{prefix}_max": float(v.max()),
    }


def minmax(values: Tensor, span_tol: float = DEGENERATE_SPAN) -> Tensor:
    """``values`` min-max normalized to [0, 1]; all ones when they span <= ``span_tol``.

    A degenerate batch (every sample equally important, e.g. a single sample) gets full
    weight 1.0, the value its samples would share with the batch maximum otherwise; the
    tolerance keeps rounding noise from being stretched to [0, 1].
    """
    lo, hi = values.min(), values.max()
    span = hi - lo
    if float(span) <= span_tol:
        return torch.ones_like(values)
    return ((values - lo) / span).clamp_(0.0, 1.0)


def normalized_magnitude(attribution: Tensor) -> Tensor:
    """|attribution| divided per sample by its maximum (Eq. 14); all-zero rows stay zero."""
    g = attribution.abs()
    peak = g.amax(-1, keepdim=True)
    return torch.where(peak > 0, g / torch.where(peak > 0, peak, 1.0), 0.0)


def importance(
    f: Network,
    x: Tensor,
    mask: Tensor | np.ndarray | list[bool],
    explainer: Explainer,
    explain: Network | None = None,
    noise_scale: Tensor | None = None,
    perturbation: str = "eq14",
) -> Importance:
    """lambda(t) of Eq. 14 for a batch of victim observations x (B, p).

    ``f`` is F as Eq. 14 compares it (actions for a Box victim, probabilities for a Discrete
    one); ``explain`` is the network whose attribution is taken (default ``f``). For a
    Discrete F pass the logits here: the probabilities sum to one, so the attribution of their
    sum is identically zero. ``mask`` marks the features the adversary controls.
    ``noise_scale`` goes to :meth:`Explainer.attribution` (SmoothGrad's per-feature scale).

    ``perturbation`` picks the compared input x' of I(t) = ||F(x) - F(x')||_inf: ``eq14``
    (x' = x * g~ * M as Eq. 14, every feature outside the mask zeroed) or ``opponent`` (only
    the masked features scaled by g~, the others kept, so I(t) measures the adversary's share).

    Ablations: ``random`` draws lambda uniform in [0, 1) from the explainer's generator,
    ``constant`` returns ``lambda_constant`` everywhere (no min-max); neither calls f.
    """
    _check_input(x)
    batch, size = x.shape
    mask_t = validate_mask(mask, size, explainer.name).to(x.device)
    if batch == 0:
        empty = x.new_zeros(0)
        return Importance(empty, empty, None if not explainer.needs_attribution else empty)
    if explainer.name == "constant":
        lam = torch.full((batch,), float(explainer.lambda_constant), device=x.device)
        return Importance(lam, lam)
    if explainer.name == "random":
        lam = torch.rand(batch, generator=explainer.generator).to(x.device)
        return Importance(lam, lam)
    x = x.detach()
    attribution = explainer.attribution(explain if explain is not None else f, x, noise_scale)
    assert attribution is not None
    with torch.no_grad():
        g_norm = normalized_magnitude(attribution)
        m = mask_t.to(g_norm.dtype)
        scale = g_norm * m if perturbation == "eq14" else g_norm * m + (1 - m)
        score = (f(x) - f(x * scale)).abs().reshape(batch, -1).amax(-1)
        raw = 1.0 / (1.0 + score)
        return Importance(minmax(raw).detach(), raw.detach(), score.detach())
