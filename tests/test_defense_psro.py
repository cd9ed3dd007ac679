"""Defense method psro and the mixture policies it ships."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import ConstantActor

from robustrl.defenses.metagame import solve_zero_sum
from robustrl.defenses.registry import defense_for, methods
from robustrl.errors import PolicyLoadError
from robustrl.games import make
from robustrl.policies.io import load_policy
from robustrl.policies.mixture import MixtureActor, read_mixture, write_mixture
from robustrl.results import DefenseSummary
from robustrl.rl.opponents import OpponentPool, PoolMember
from robustrl.specs import DEFENSE_METHODS, AuditSpec, DefenseSpec

SMALL = {"num_envs": 16, "num_steps": 32, "num_minibatches": 2, "update_epochs": 1}
ATTACK_STEPS = 512


# --- the registry ----------------------------------------------------------------------------


def test_every_spec_method_has_a_defense_and_the_schema_lists_them(repo: Path):
    assert methods() == tuple(DEFENSE_METHODS)
    for method in DEFENSE_METHODS:
        assert defense_for(DefenseSpec(method=method)).method == method  # type: ignore[arg-type]
    schema = json.loads((repo / "schemas" / "defense.schema.json").read_text())
    assert schema["properties"]["method"]["enum"] == list(DEFENSE_METHODS)


def test_the_population_fields_key_psro_jobs():
    base = DefenseSpec(method="psro").key_fields()
    changed = DefenseSpec(method="psro", meta_episodes=7).key_fields()
    assert "meta_episodes" not in base and changed["meta_episodes"] == 7
    assert "meta_episodes" not in DefenseSpec(method="ppo", meta_episodes=7).key_fields()


# --- mixture policies ------------------------------------------------------------------------


def test_a_mixture_plays_one_member_per_episode_with_its_weights():
    actor = MixtureActor([ConstantActor(0), ConstantActor(1)], [0.25, 0.75], "m", seed=0)
    obs = np.zeros((400, 3), dtype=np.float32)
    first = actor.act(obs)
    for _ in range(5):  # no episode ended: every environment keeps its member
        assert np.array_equal(actor.act(obs), first)
    assert 0.65 < first.mean() < 0.85  # member 1 in about 3/4 of the environments
    done = np.zeros(400, dtype=bool)
    done[:200] = True
    counts = []
    for _ in range(50):
        actor.episodes_ended(done)
        now = actor.act(obs)
        assert np.array_equal(now[200:], first[200:])  # the others play on
        counts.append(now[:200].mean())
    assert 0.7 < float(np.mean(counts)) < 0.8
    assert not np.array_equal(now[:200], first[:200])  # the ended ones drew again


def test_mixture_cards_round_trip_and_bad_ones_are_refused(tmp_path: Path):
    weights = tmp_path / "a.safetensors"
    path = write_mixture(
        tmp_path / "sub" / "v.mixture.json",
        ["zoo:pong/victim", weights, "zoo:pong/regular-1"],
        [0.6, 0.4, 0.0],
        name="t",
        seat=1,
    )
    card = read_mixture(path)
    assert card.members == ("zoo:pong/victim", str(path.parent / "../a.safetensors"))
    assert card.weights == pytest.approx((0.6, 0.4)) and card.seat == 1
    stored = json.loads(path.read_text())["members"]
    assert stored[1]["policy"] == "../a.safetensors"  # relative to the card

    def bad(members: Any, **extra: Any) -> str:
        bad_path = tmp_path / "bad.mixture.json"
        body = {"format": "robustrl-mixture/1", "members": members, **extra}
        bad_path.write_text(json.dumps(body))
        with pytest.raises(PolicyLoadError) as err:
            read_mixture(bad_path)
        return str(err.value)

    assert "members[0].policy" in bad([{"policy": "python:os:system", "weight": 1.0}])
    assert "members[0].policy" in bad([{"policy": "x.pkl", "weight": 1.0}])
    assert "members[0].policy" in bad([{"policy": "y.mixture.json", "weight": 1.0}])
    # A zoo name out of the zoo's rule (it raised a ValidationError, exit 1, when played).
    assert "members[1].policy: zoo reference" in bad(
        [{"policy": "zoo:pong/victim", "weight": 0.5}, {"policy": "zoo:../../x", "weight": 0.5}]
    )
    assert "sum to" in bad([{"policy": "zoo:pong/victim", "weight": 0.5}])
    assert "members[0].weight" in bad([{"policy": "zoo:pong/victim", "weight": -1}])
    assert "members[0].weight" in bad([{"policy": "zoo:pong/victim", "weight": float("nan")}])
    assert "members" in bad([])
    assert "seat" in bad([{"policy": "zoo:pong/victim", "weight": 1.0}], seat=3)
    (tmp_path / "c.mixture.json").write_text("{not json")
    with pytest.raises(PolicyLoadError, match="not a JSON"):
        read_mixture(tmp_path / "c.mixture.json")


def test_every_loader_plays_a_mixture_and_a_pool_hands_it_whole_batches(tmp_path: Path, cli):
    members = ["zoo:pong/victim", "zoo:pong/regular-1"]
    path = write_mixture(tmp_path / "m.mixture.json", members, [0.5, 0.5], "m", 1)
    with make("pong", num_envs=4, seed=0) as game:
        loaded = load_policy(str(path), game, 1, seed=3)
        assert loaded.module is None and getattr(loaded.actor, "per_episode", False)
        with pytest.raises(PolicyLoadError, match="seat 1, not seat 0"):
            load_policy(str(path), game, 0)
        seen: list[int] = []

        class Counting:
            per_episode = True

            def act(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
                seen.append(len(obs))
                return loaded.actor.act(obs, deterministic)

        regular = load_policy("zoo:pong/regular-1", game, 1).actor
        pool = OpponentPool(
            [PoolMember("m", Counting()), PoolMember("r", regular, deterministic=True)], 4, seed=1
        )
        obs = game.reset(0)[1]
        for _ in range(5):
            actions = pool.act(obs)
            mine = pool.assignment == 0
            assert mine.any() and not mine.all()  # both members play (seed 1)
            np.testing.assert_array_equal(actions[~mine], regular.act(obs[~mine]))
        assert seen == [4] * 5  # the mixture saw every environment, every step
    result = cli(
        "evaluate", "--game", "pong", "--seat", "1", "--policy", path,
        "--opponent", "random", "--episodes", "6", "--json",
    )  # fmt: skip
    assert result.code == 0, result.err
    assert result.json()["episodes"] == 6


# --- the rounds on pong ----------------------------------------------------------------------


def _spec(**defense: Any) -> AuditSpec:
    return AuditSpec.model_validate(
        {
            "victim": {"game": "pong", "seat": 1, "policy": "zoo:pong/victim"},
            "attacks": [
                {
                    "method": "baseline",
                    "timesteps": ATTACK_STEPS,
                    "seeds": 1,
                    "ppo": SMALL,
                    "eval_every": 512,
                    "eval_episodes": 10,
                }
            ],
            "defense": {
                "method": "psro",
                "mixes": [0.5],
                "timesteps": 512,
                "seeds": 1,
                "rounds": 2,
                "population_seeds": 1,
                "meta_episodes": 10,
                "retain_target": 0.01,
                "ppo": SMALL,
                **defense,
            },
            "evaluation": {"episodes": 20, "bootstrap_samples": 200},
            "executor": {"workers": 1},
        }
    )


@pytest.fixture(scope="module")
def psro_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, DefenseSummary]:
    from robustrl import api

    run = tmp_path_factory.mktemp("psro") / "run"
    return run, api.defend(_spec(), run, progress=False)


@pytest.mark.slow  # two rounds on pong with one-iteration budgets: about a minute on a busy core
def test_psro_solves_the_meta_game_and_ships_the_versions_mixture(
    psro_run: tuple[Path, DefenseSummary],
):
    run, summary = psro_run
    assert summary.method == "psro" and summary.population is not None
    assert summary.population.meta == "nash"
    (folder,) = (run / "defense").glob("mix-0.50-seed-0-*")
    (chain,) = (run / "defense" / "chains").glob("mix-0.50-seed-0-*")
    job = json.loads((folder / "result.json").read_text())
    first, second = job["rounds"]
    # Round 1: the original victim against the attack's adversary; round 2 adds round 1's
    # version (row) and its fresh best response (column).
    game1, game2 = first["metagame"], second["metagame"]
    assert game1["versions"] == ["zoo:pong/victim", first["victim"]]
    assert len(game1["members"]) == 1 and len(game1["win_rates"]) == 2
    assert game2["versions"] == [*game1["versions"], second["victim"]]
    assert game2["members"] == [*game1["members"], first["reattacks"][0]["adversary"]]
    # Earlier entries are reused, the equilibria solve the recorded matrices.
    assert [row[:1] for row in game2["win_rates"][:2]] == game1["win_rates"]
    before = solve_zero_sum(game2["win_rates"][:2])
    assert game2["adversary_weights"] == pytest.approx(list(before.columns), abs=1e-6)
    assert game2["training_value"] == pytest.approx(before.value, abs=1e-6)
    whole = solve_zero_sum(game2["win_rates"])
    assert game2["victim_weights"] == pytest.approx(list(whole.rows), abs=1e-6)
    assert game2["value"] == pytest.approx(whole.value, abs=1e-6)
    # The round's version trained against the adversaries' Nash mixture: its card says so.
    card = json.loads((chain / "round-2" / "victim.json").read_text())
    assert card["training"]["method"] == "defense/psro"
    # The shipped policy is the mixture; the re-attacks trained against it.
    assert job["victim"] == second["mixture"] and job["victim"].endswith(".mixture.json")
    mixture = read_mixture(run / job["victim"])
    kept = [w for w in game2["victim_weights"] if w > 0]
    assert mixture.weights == pytest.approx(kept / np.sum(kept))
    adversary = run / second["reattacks"][0]["adversary"]
    assert f"round-2/reattack-seed-{second['reattacks'][0]['seed']}" in str(adversary)
    trained_on = json.loads(adversary.with_suffix(".json").read_text())["training"]["victim"]
    assert trained_on["policy"]["ref"].endswith("round-2/victim.mixture.json")
    assert job["final_reattacks"] == second["reattacks"]
    # Exploitability and generalization per round, as for every defense.
    (row,) = summary.mixes
    assert row.exploitability is not None and row.exploitability.n == 1
    assert [s.defender_timesteps for s in row.rounds or []] == [512, 1024]
    assert 0 <= row.generalization.mean <= 1


@pytest.mark.slow  # the psro run behind it
def test_every_round_has_generalization_and_the_plot_shows_the_re_attack_cost(
    psro_run: tuple[Path, DefenseSummary],
):
    from robustrl.report.plots import exploitability_svg

    run, summary = psro_run
    (folder,) = (run / "defense").glob("mix-0.50-seed-0-*")
    job = json.loads((folder / "result.json").read_text())
    for record in job["rounds"]:  # the mixture's generalization, what the round ships
        assert 0 <= record["generalization"]["value"] <= 1
    (row,) = summary.mixes
    for s in row.rounds or []:
        assert s.generalization_retained is not None and s.exploitability is not None
    svg = exploitability_svg(summary, standalone=True)
    assert svg is not None and "Re-attack cost" in svg and "timesteps to 50%" in svg


@pytest.mark.slow  # one psro round on pong with one-iteration budgets and its re-attack
def test_psro_ships_the_distilled_network_and_re_attacks_it(tmp_path: Path):
    from robustrl import api

    run = tmp_path / "run"
    api.defend(
        _spec(rounds=1, ship="distilled", distill_steps=512, distill_epochs=2),
        run,
        progress=False,
    )
    (folder,) = (run / "defense").glob("mix-0.50-seed-0-*")
    (chain,) = (run / "defense" / "chains").glob("mix-0.50-seed-0-*")
    job = json.loads((folder / "result.json").read_text())
    (first,) = job["rounds"]
    assert first["distilled"].endswith("round-1/victim.distilled.safetensors")
    assert first["mixture"].endswith("round-1/victim.mixture.json")
    assert (chain / "round-1" / "victim.distilled.safetensors").is_file()
    assert job["victim"] == first["distilled"]
    assert first["distillation"]["samples"] == 512 and first["distillation"]["epochs"] == 2
    card = json.loads((run / first["distilled"]).with_suffix(".json").read_text())
    assert card["name"].endswith("/distilled")
    assert card["training"]["distilled"]["samples"] == 512
    assert card["training"]["timesteps"] == 512  # the round's version's retraining
    adversary = run / first["reattacks"][0]["adversary"]
    trained_on = json.loads(adversary.with_suffix(".json").read_text())["training"]["victim"]
    assert trained_on["policy"]["ref"].endswith("round-1/victim.distilled.safetensors")
    # What ships is an ordinary network: it loads and plays like any policy.
    with make("pong", num_envs=1) as probe:
        loaded = load_policy(str(run / first["distilled"]), probe, 1)
    assert loaded.module is not None
