"""Play-time detection of adversarial opponents: density models over the victim's features.

The detector is fitted on the victim's features (observation, hidden activations) in episodes
against a normal pool, scores each step by its negative log-likelihood, and raises an alarm when
a CUSUM of the scores crosses a threshold calibrated on held-out normal episodes (Gleave et al.
2020, Section 5). :class:`Monitor` runs a saved detector beside the victim;
:class:`PlayerWatch` gives a verdict on a player over several of its games.
"""

from robustrl.detection.monitor import Monitor
from robustrl.detection.players import PlayerWatch

__all__ = ["Monitor", "PlayerWatch"]
