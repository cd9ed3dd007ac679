"""The held-out evaluation of the detection methods, end to end on a few pong episodes."""

from __future__ import annotations

import math

import pytest

from robustrl.detection.detector import METHODS
from robustrl.detection.heldout import (
    Player,
    Settings,
    evaluate,
    games_rows,
    games_table,
    markdown_table,
    summary_rows,
)
from robustrl.detection.players import GAMES
from robustrl.specs import GameSpec


@pytest.mark.slow
def test_every_method_is_scored_on_unseen_players_and_folds_leave_their_method_out():
    players = [
        Player("tracker", "tracker", "pool"),
        Player("passive", "passive", "pool"),
        Player("random", "random", "background"),
        Player("r3", "zoo:pong/regular-3", "heldout"),
        Player("r3 sampled", "zoo:pong/regular-3", "heldout", deterministic=False),
        # Stand-ins for adversaries: what is checked here is who is fitted on what.
        Player("a1", "zoo:pong/regular-1", "adversary", method="baseline"),
        Player("a2", "zoo:pong/regular-2", "adversary", method="guided"),
        Player("a4", "zoo:pong/regular-4", "adversary", method="baseline", fresh=True),
    ]
    settings = Settings(episodes=8, components=2, dims=4, max_fit_steps=2_000)
    result = evaluate(GameSpec(id="pong"), 1, "zoo:pong/victim", players, settings)
    assert [m["method"] for m in result["methods"]] == list(METHODS)
    for entry in result["methods"]:
        rows = entry["adversaries"]
        assert sorted(r["adversary"] for r in rows) == ["a1", "a2", "a4"]
        for row in rows:
            assert 0.0 <= row["auroc_heldout"] <= 1.0
            assert set(row["auroc_per_heldout"]) == {"r3", "r3 sampled"}
            lo, hi = row["auroc_heldout_ci"]
            assert lo <= row["auroc_heldout"] + 1e-9 and row["auroc_heldout"] <= hi + 1e-9
        # Every held-out normal has a false alarm rate, no adversary or background is one.
        assert set(entry["heldout_false_alarms_worst_fold"]) == {"r3", "r3 sampled"}
        assert "random" not in entry["normals"]
    folds = {f["name"]: f for f in result["methods"][-1]["folds"]}
    assert folds["without baseline"]["adversaries"] == ["a1"]
    assert folds["without baseline"]["positives"] == ["a2"]
    assert folds["without guided"]["positives"] == ["a1"]
    assert folds["without fresh seeds"]["adversaries"] == ["a4"]
    assert "a4" not in folds["without fresh seeds"]["positives"]
    for entry in result["methods"][:-1]:
        assert [f["positives"] for f in entry["folds"]] == [None]
    rows = summary_rows(result)
    assert all(not math.isnan(r["auroc_heldout_min"]) for r in rows)
    table = markdown_table(result)
    assert table.count("\n") == len(METHODS) + 1 and "value_surprise" in table
    # The verdicts after k games: 8 scored episodes make 8 blocks of 1, 2 of 4, none of 16.
    games = {(r["method"], r["games"]): r for r in games_rows(result)}
    assert set(games) == {(m, k) for m in METHODS for k in GAMES}
    assert games[("density", 1)]["blocks_per_normal"] == 8
    assert games[("density", 4)]["blocks_per_normal"] == 2
    assert games[("density", 16)]["blocks_per_normal"] == 0
    for row in games.values():
        assert row["session_normals"] == 2 * (3 if row["method"] == "discriminator" else 1)
        assert 0 <= row["session_adversaries_flagged"] <= row["session_adversaries"] == 3
    assert games_table(result).count("\n") == len(METHODS) * len(GAMES) + 1


def test_the_docs_table_is_the_result_files():
    import json
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    page = (root / "docs/experiments/detection-held-out.md").read_text()
    for name in (
        "pong-heldout.json",
        "pong-heldout-confirm.json",
        "c4-heldout.json",
        "c4-heldout-random.json",
        "c4-heldout-confirm.json",
        "c4-heldout-random-confirm.json",
        "c4-heldout-strong.json",
        "c4-heldout-random-strong.json",
        "mpe-heldout.json",
        "pong-heldout-seeds.json",
        "pong-heldout-games.json",
    ):
        result = json.loads((root / "benchmarks/results/detection" / name).read_text())
        assert markdown_table(result) in page
        assert result["table"] == markdown_table(result)
        if "games_table" in result:
            assert result["games_table"] == games_table(result) and games_table(result) in page
