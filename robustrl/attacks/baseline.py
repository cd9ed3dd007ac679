"""``baseline``: PPO on the game reward against the frozen victim (Gleave et al. 2020).

It adds nothing to PPO: the adversary only plays the victim and learns from the outcomes.
"""

from __future__ import annotations

from robustrl.attacks.registry import Attack, register


@register
class Baseline(Attack):
    """Plain PPO against the black-box victim."""

    method = "baseline"
