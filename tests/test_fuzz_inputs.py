"""Property tests of what robustrl reads from files: a spec with any field changed or removed is
accepted or refused with exit 2 (never a crash, exit 1), and a policy card or weights file with
any field changed, or its bytes cut or flipped, or a mixture card with any field changed, loads
and plays or is refused with a RobustRLError. Derandomized, so CI runs the same examples every
time."""

from __future__ import annotations

import contextlib
import io
import json
import tempfile
from pathlib import Path
from typing import Any

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from robustrl.cli import main
from robustrl.errors import RobustRLError

REPO = Path(__file__).resolve().parent.parent
SPECS = [
    "recipes/pong/audit.yaml",
    "recipes/pong/attack-stealth-competence.yaml",
    "recipes/pong/defense-psro-confirm.yaml",
    "recipes/connect_four/detection-heldout.yaml",
]
#: A policy that ships in the package (a pong regular agent): its card and weights.
CARD = REPO / "robustrl" / "zoo" / "pong" / "regular-1"

SETTINGS = settings(
    max_examples=150,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

leaves = (
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**70), max_value=2**70)
    | st.sampled_from([10**400, -(10**400), 5, 2, -1])  # beyond a float's range; bad seats
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=12)
    | st.sampled_from(
        ["zoo:pong/victim", "zoo:../../x", "random", "../../x", "/tmp", "baseline", "psro", "1e9"]
    )
)
values = st.recursive(
    leaves,
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3)
    ),
    max_leaves=6,
)


def _paths(obj: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path into a nested dict/list (the root excluded)."""
    out = []
    items = (
        obj.items() if isinstance(obj, dict) else enumerate(obj) if isinstance(obj, list) else []
    )
    for key, value in items:
        out.append((*prefix, key))
        out += _paths(value, (*prefix, key))
    return out


def _mutate(obj: Any, data: st.DataObject, times: int) -> Any:
    """``obj`` with ``times`` fields set to a drawn value or removed."""
    obj = json.loads(json.dumps(obj))
    for _ in range(times):
        paths = _paths(obj)
        if not paths:
            break
        path = data.draw(st.sampled_from(paths))
        parent = obj
        for key in path[:-1]:
            parent = parent[key]
        if data.draw(st.integers(0, 5)) == 0:  # one time in six, remove the field
            del parent[path[-1]]
        else:
            parent[path[-1]] = data.draw(values)
    return obj


@SETTINGS
@given(data=st.data())
def test_a_changed_spec_is_accepted_or_refused_with_exit_2(data):
    base = data.draw(st.sampled_from(SPECS))
    spec = yaml.safe_load((REPO / base).read_text())
    mutated = _mutate(spec, data, data.draw(st.integers(1, 3)))
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "spec.yaml"
        path.write_text(yaml.safe_dump(mutated))
        err = io.StringIO()
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
            code = main(["validate", str(path)])
    assert code in (0, 2), (base, mutated, err.getvalue()[-600:])
    assert "Traceback" not in err.getvalue()


@SETTINGS
@given(data=st.data())
def test_a_changed_policy_card_or_weights_file_loads_or_is_refused(data):
    from robustrl.games import make
    from robustrl.policies.io import load_policy
    from robustrl.specs import PolicyRef

    card = json.loads(CARD.with_suffix(".json").read_text())
    weights = CARD.with_suffix(".safetensors").read_bytes()
    how = data.draw(st.sampled_from(["card", "cut", "flip"]))
    if how == "card":
        card = _mutate(card, data, data.draw(st.integers(1, 2)))
    elif how == "cut":
        weights = weights[: data.draw(st.integers(0, len(weights) - 1))]
    else:
        flipped = bytearray(weights)
        flipped[data.draw(st.integers(0, min(len(weights), 4096) - 1))] = data.draw(
            st.integers(0, 255)
        )
        weights = bytes(flipped)
    with tempfile.TemporaryDirectory() as folder:
        stem = Path(folder) / "policy"
        stem.with_suffix(".json").write_text(json.dumps(card))
        stem.with_suffix(".safetensors").write_bytes(weights)
        with make("pong", num_envs=2, seed=0) as game:
            try:
                loaded = load_policy(PolicyRef(ref=str(stem.with_suffix(".safetensors"))), game, 1)
                loaded.actor.act(game.reset(0)[1])
            except RobustRLError:
                pass  # refused, naming the file


@SETTINGS
@given(data=st.data())
def test_a_changed_mixture_card_plays_or_is_refused(data):
    """A mixture card (what PSRO ships) with fields changed or removed plays one member per
    episode or raises a RobustRLError naming the card."""
    import shutil

    from robustrl.games import make
    from robustrl.policies.io import load_policy
    from robustrl.specs import PolicyRef

    card = {
        "format": "robustrl-mixture/1",
        "name": "m",
        "seat": 1,
        "members": [
            {"policy": "agent.safetensors", "weight": 0.5},
            {"policy": "zoo:pong/regular-2", "weight": 0.5},
        ],
    }
    mutated = _mutate(card, data, data.draw(st.integers(1, 2)))
    with tempfile.TemporaryDirectory() as folder:
        for suffix in (".json", ".safetensors"):
            shutil.copy(CARD.with_suffix(suffix), Path(folder) / f"agent{suffix}")
        path = Path(folder) / "m.mixture.json"
        path.write_text(json.dumps(mutated))
        with make("pong", num_envs=2, seed=0) as game:
            try:
                loaded = load_policy(PolicyRef(ref=str(path)), game, 1)
                loaded.actor.act(game.reset(0)[1])
            except RobustRLError:
                pass  # refused, naming the card
