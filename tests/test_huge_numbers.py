"""Numbers beyond a float's range, and seats out of range, in the files and specs robustrl
reads: JSON and YAML read integers of any length, and float() of one raises OverflowError. Each
is refused with exit 2 naming the file and field, and the message shows the value cut short."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from robustrl.numbers import SHOWN_CHARS, finite_float, shown

HUGE = 10**400
PONG_REGULAR = Path(__file__).resolve().parent.parent / "robustrl" / "zoo" / "pong" / "regular-1"


def test_finite_float_refuses_what_is_not_a_finite_number():
    assert finite_float(3) == 3.0 and finite_float(np.float32(0.5)) == 0.5
    for value in (HUGE, -HUGE, math.inf, math.nan, True, np.bool_(True), "1.5", None, [1]):
        assert finite_float(value) is None, value
    assert len(shown(HUGE)) == SHOWN_CHARS and shown(12) == "12"


def _copy_regular(folder: Path, **card_fields) -> Path:
    card = json.loads(PONG_REGULAR.with_suffix(".json").read_text())
    architecture = card_fields.pop("architecture", {})
    card["architecture"].update(architecture)
    card.update(card_fields)
    (folder / "agent.json").write_text(json.dumps(card))
    shutil.copy(PONG_REGULAR.with_suffix(".safetensors"), folder / "agent.safetensors")
    return folder / "agent.safetensors"


def _spec(folder: Path, victim: str, game: str = "{id: pong}", heldout: str = "random") -> Path:
    path = folder / "spec.yaml"
    path.write_text(
        f"victim: {{game: {game}, policy: '{victim}'}}\n"
        "attacks: [{method: baseline, timesteps: 2048, seeds: 1}]\n"
        f"evaluation: {{heldout_regulars: ['{heldout}']}}\ndefense: null\n"
    )
    return path


@pytest.mark.parametrize(
    ("field", "card"),
    [
        ("obs_clip", {"architecture": {"obs_clip": HUGE}}),
        ("obs_epsilon", {"architecture": {"obs_epsilon": -HUGE}}),
        ("log_std_init", {"architecture": {"log_std_init": HUGE}}),
        ("seat", {"seat": 5}),
    ],
)
def test_a_policy_card_with_a_number_out_of_range_is_refused(tmp_path, cli, field, card):
    policy = _copy_regular(tmp_path, **card)
    result = cli("validate", _spec(tmp_path, str(policy)))
    assert result.code == 2, result.err
    assert "agent.json" in result.err and field in result.err
    assert str(HUGE) not in result.err


def test_a_mixture_weight_beyond_a_float_is_refused(tmp_path, cli):
    _copy_regular(tmp_path)
    mixture = tmp_path / "m.mixture.json"
    mixture.write_text(
        '{"format": "robustrl-mixture/1", "seat": 1, "members": '
        f'[{{"policy": "agent.safetensors", "weight": {HUGE}}}]}}'
    )
    result = cli("validate", _spec(tmp_path, "zoo:pong/victim", heldout=str(mixture)))
    assert result.code == 2, result.err
    assert "m.mixture.json" in result.err and "members[0].weight" in result.err
    assert str(HUGE) not in result.err


def test_a_game_option_beyond_a_float_is_refused(tmp_path, cli):
    spec = _spec(tmp_path, "zoo:pong/victim", game=f"{{id: pong, kwargs: {{shaping: {HUGE}}}}}")
    result = cli("validate", spec)
    assert result.code == 2, result.err
    assert "victim.game" in result.err and "shaping" in result.err
    assert str(HUGE) not in result.err
