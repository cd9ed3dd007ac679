"""Policy cards: the JSON file beside every saved policy that says what it is and how it did."""

from __future__ import annotations

import datetime as _dt
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from robustrl._version import __version__


class PolicyCard(BaseModel):
    """What a saved policy is: architecture, game, seat, training and evaluation results.

    Unknown keys are kept (``extra="allow"``) so cards written by newer versions still load.
    """

    model_config = ConfigDict(extra="allow")

    format: str = Field(default="robustrl-policy/1", description="Card format version.")
    name: str | None = Field(default=None, description="A name, e.g. pong/victim.")
    architecture: dict[str, Any] = Field(description="Architecture.to_dict() of the network.")
    game: dict[str, Any] = Field(description="The GameSpec the policy was trained on.")
    seat: int | None = Field(default=None, description="The seat it plays.")
    observation_shape: list[int] = Field(description="Observation shape it expects.")
    action: dict[str, Any] = Field(description="ActionSpec.to_dict() of its actions.")
    training: dict[str, Any] = Field(
        default_factory=dict, description="How it was trained: method, timesteps, seed, command."
    )
    evaluation: dict[str, Any] = Field(default_factory=dict, description="Measured results.")
    robustrl_version: str = Field(default=__version__)
    created: str = Field(
        default_factory=lambda: _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    )

    @classmethod
    def of(
        cls,
        model: Any,
        game: dict[str, Any],
        seat: int | None,
        observation_shape: list[int],
        **fields: Any,
    ) -> PolicyCard:
        """The card of ``model`` (an ``ActorCritic``): its architecture and action from the
        model, the game it plays and the seat; ``fields`` are the card's other fields (name,
        training, evaluation)."""
        return cls(
            architecture=model.arch.to_dict(),
            game=game,
            seat=seat,
            observation_shape=list(observation_shape),
            action=model.arch.action.to_dict(),
            **fields,
        )
