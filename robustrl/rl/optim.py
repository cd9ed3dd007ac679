"""Adam over one flat buffer: the PPO update's optimizer, without per-tensor overhead.

A 64-64 actor-critic has a dozen small parameter tensors, and ``torch.optim.Adam`` with
``clip_grad_norm_`` spends most of its time in per-tensor Python and dispatch overhead
(about 0.7 ms per minibatch here, as long as the forward pass). :class:`FlatAdam` puts every
parameter, gradient and moment into one contiguous buffer each (the parameters become views of
it), so zeroing the gradients, scaling them and each Adam step are a handful of operations on
one tensor.

It computes exactly what ``torch.optim.Adam(params, lr, eps=eps, foreach=True)`` after
``torch.nn.utils.clip_grad_norm_(params, max_norm)`` computes (Kingma & Ba 2015, Algorithm 1,
with PyTorch's bias-correction order), bit for bit: the element-wise operations are the same and
in the same order; only the grouping into tensors differs. ``tests/test_optim.py`` checks it
against torch's. Its state dict has torch's format, so checkpoints carry the same content.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import torch
from torch import nn


class FlatAdam:
    """Adam on parameters that share one flat buffer (they are re-pointed into it).

    :param params: the parameters to optimize; their values are kept, their storage becomes
        a slice of one buffer, and their ``.grad`` a slice of another.
    :param lr: the learning rate (``param_groups[0]["lr"]``, which callers may change).
    :param betas: Adam's decay rates of the first and second moments.
    :param eps: the term added to the denominator.
    """

    def __init__(
        self,
        params: Iterable[nn.Parameter],
        lr: float,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
    ) -> None:
        self.params = list(params)
        if not self.params:
            raise ValueError("FlatAdam needs at least one parameter")
        dtype = self.params[0].dtype
        self.size = sum(p.numel() for p in self.params)
        self.flat = torch.empty(self.size, dtype=dtype)
        self.grad = torch.zeros(self.size, dtype=dtype)
        self.exp_avg = torch.zeros(self.size, dtype=dtype)
        self.exp_avg_sq = torch.zeros(self.size, dtype=dtype)
        self._slices: list[tuple[int, int]] = []
        offset = 0
        for p in self.params:
            n = p.numel()
            self.flat[offset : offset + n].copy_(p.detach().reshape(-1))
            self._slices.append((offset, n))
            offset += n
        self._grad_views = [self._view(self.grad, i) for i in range(len(self.params))]
        self._rebind()
        self.steps = 0
        self.betas = betas
        self.eps = eps
        self.param_groups: list[dict[str, Any]] = [{"lr": lr, "betas": betas, "eps": eps}]

    def _view(self, buffer: torch.Tensor, i: int) -> torch.Tensor:
        offset, n = self._slices[i]
        return buffer[offset : offset + n].view_as(self.params[i])

    def _rebind(self) -> None:
        """Point every parameter's data and gradient into the flat buffers."""
        with torch.no_grad():
            for i, p in enumerate(self.params):
                p.data = self._view(self.flat, i)
                p.grad = self._grad_views[i]

    def zero_grad(self) -> None:
        """Zero the gradients in place (autograd then accumulates into the flat buffer)."""
        for p, view in zip(self.params, self._grad_views, strict=True):
            if p.grad is not view:
                p.grad = view  # something replaced it: point it back
        self.grad.zero_()

    @torch.no_grad()
    def clip_grad_norm_(self, max_norm: float) -> torch.Tensor:
        """Scale the gradients to global 2-norm at most ``max_norm``; returns the norm.

        The same as ``torch.nn.utils.clip_grad_norm_``: per-tensor norms, their norm, one factor.
        """
        norms = torch._foreach_norm(self._grad_views, 2.0)  # per-tensor vector_norm, in C++
        total = torch.linalg.vector_norm(torch.stack(norms), 2.0)
        factor = torch.clamp(max_norm / (total + 1e-6), max=1.0)
        self.grad.mul_(factor)
        return total

    @torch.no_grad()
    def step(self) -> None:
        """One Adam step on the gradients in the flat buffer."""
        lr = self.param_groups[0]["lr"]
        beta1, beta2 = self.betas
        self.steps += 1
        self.exp_avg.lerp_(self.grad, 1 - beta1)
        self.exp_avg_sq.mul_(beta2).addcmul_(self.grad, self.grad, value=1 - beta2)
        bias_correction1 = 1 - beta1**self.steps
        bias_correction2 = 1 - beta2**self.steps
        denom = (self.exp_avg_sq.sqrt() / math.sqrt(bias_correction2)).add_(self.eps)
        self.flat.addcdiv_(self.exp_avg, denom, value=-(lr / bias_correction1))

    # -- checkpoints (torch.optim.Adam's format) -------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        """The state as ``torch.optim.Adam.state_dict()`` gives it (moments per parameter)."""
        state = {}
        if self.steps:
            for i in range(len(self.params)):
                state[i] = {
                    "step": torch.tensor(float(self.steps)),
                    "exp_avg": self._view(self.exp_avg, i).clone(),
                    "exp_avg_sq": self._view(self.exp_avg_sq, i).clone(),
                }
        group = {
            "lr": self.param_groups[0]["lr"],
            "betas": self.betas,
            "eps": self.eps,
            "params": list(range(len(self.params))),
        }
        return {"state": state, "param_groups": [group]}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a state from :meth:`state_dict` (or from ``torch.optim.Adam``'s)."""
        groups = state["param_groups"]
        if len(groups) != 1 or len(groups[0]["params"]) != len(self.params):
            raise ValueError("the optimizer state is for other parameters")
        self.param_groups[0]["lr"] = groups[0]["lr"]
        per_param = state["state"]
        self.exp_avg.zero_()
        self.exp_avg_sq.zero_()
        self.steps = 0
        for i in range(len(self.params)):
            entry = per_param.get(i, per_param.get(str(i)))
            if entry is None:
                continue
            self._view(self.exp_avg, i).copy_(entry["exp_avg"])
            self._view(self.exp_avg_sq, i).copy_(entry["exp_avg_sq"])
            self.steps = int(entry["step"])
