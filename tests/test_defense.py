"""The defense: pools, retraining, the per-mix table, Pareto summary and bad defense specs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from robustrl.defenses.pools import check_pools, resolve_pools
from robustrl.defenses.retrain import pool_members, retrain_policy
from robustrl.defenses.summary import pareto, summarize_mix
from robustrl.errors import SpecError
from robustrl.evaluation.measures import robustness_entry
from robustrl.games import make
from robustrl.games.scripted import scripted_player
from robustrl.policies.actor import ScriptedActor
from robustrl.policies.actor_critic import ActorCritic, Architecture, architecture_for
from robustrl.rl import checkpoint
from robustrl.specio import parse_spec
from robustrl.specs import EvalSpec, PPOConfig

SMALL = {"num_envs": 16, "num_steps": 32, "num_minibatches": 2, "update_epochs": 1}
YSNP = {"id": "you_shall_not_pass", "kwargs": {"body": "ant"}}
EVAL = EvalSpec(episodes=20, bootstrap_samples=200)


def _row(mix: float, robust: float, retained: float) -> dict:
    return {
        "mix": mix,
        "robustness_vs_reattack": {"mean": robust},
        "generalization_retained": {"mean": retained},
    }


def test_pareto_frontier_and_the_recommended_mix():
    rows = [
        _row(0.0, 0.20, 1.05),
        _row(0.25, 0.30, 0.95),
        _row(0.5, 0.25, 0.90),  # dominated by 0.25
        _row(1.0, 0.60, 0.70),
    ]
    summary = pareto(rows, retain_target=0.9)
    assert summary["frontier"] == [0.0, 0.25, 1.0]
    assert summary["recommended"] == 0.25 and summary["target_met"]
    assert "90%" in summary["rule"]
    # At 99% only mix 0.0 (105%) qualifies, so it wins despite the lowest robustness.
    only_one = pareto(rows, retain_target=0.99)
    assert only_one["recommended"] == 0.0 and only_one["target_met"]
    # Without it nothing keeps 99%: the mix that keeps the most, and the target is not met.
    strict = pareto(rows[1:], retain_target=0.99)
    assert strict["recommended"] == 0.25 and not strict["target_met"]


def test_robustness_turns_the_adversary_interval_around():
    entry = robustness_entry(30, 100, 0.95)
    assert entry["value"] == pytest.approx(0.7)
    lo, hi = entry["ci"]
    assert lo < 0.7 < hi and hi - lo < 0.2


def test_summarize_mix_reports_every_field_across_seeds():
    def job(seed: int, gen: float) -> dict:
        point = {"value": gen, "ci": [gen - 0.05, gen + 0.05]}
        return {
            "seed": seed,
            "victim": f"v{seed}",
            "robustness_vs_original_adversary": point,
            "robustness_vs_reattack": point,
            "generalization": point,
        }

    row = summarize_mix(0.5, [job(0, 0.4), job(1, 0.6)], {"value": 0.5, "ci": [0.4, 0.6]}, EVAL)
    assert row["generalization"]["mean"] == pytest.approx(0.5)
    assert row["generalization_retained"]["per_seed"] == {"0": 0.8, "1": pytest.approx(1.2)}
    assert row["generalization_original"]["value"] == 0.5
    for name in ("robustness_vs_original_adversary", "robustness_vs_reattack"):
        assert set(row[name]["per_seed"]) == {"0", "1"}


def test_default_pools_split_the_zoo_regulars():
    spec = parse_spec({"victim": {"game": "pong", "policy": "zoo:pong/victim"}})
    pools = resolve_pools(spec, victim_seat=1)
    assert [r.ref for r in pools.training] == ["zoo:pong/regular-1", "zoo:pong/regular-2"]
    assert [r.ref for r in pools.heldout] == ["zoo:pong/regular-3", "zoo:pong/regular-4"]
    named = parse_spec(
        {
            "victim": {"game": "pong", "policy": "zoo:pong/victim"},
            "evaluation": {"heldout_regulars": ["zoo:pong/regular-1"]},
        }
    )
    pools = resolve_pools(named, victim_seat=1)
    assert "zoo:pong/regular-1" not in [r.ref for r in pools.training]
    # The zoo's strangers are normal players kept out of every default pool.
    assert "zoo:pong/stranger-1" not in [r.ref for r in [*pools.training, *pools.heldout]]


def test_a_runner_is_refused_as_a_blocker():
    spec = parse_spec(
        {
            "victim": {"game": YSNP, "seat": 0, "policy": "zoo:you_shall_not_pass-ant/victim"},
            "defense": {"regulars": ["zoo:you_shall_not_pass-ant/victim"]},
        }
    )
    with pytest.raises(SpecError, match=r"defense.regulars\[0\].*seat 0"):
        check_pools(spec, victim_seat=0)


def test_a_regular_of_another_game_is_refused():
    spec = parse_spec(
        {
            "victim": {"game": "pong", "policy": "zoo:pong/victim"},
            "evaluation": {"heldout_regulars": ["zoo:you_shall_not_pass-ant/regular-1"]},
        }
    )
    with pytest.raises(SpecError, match=r"evaluation.heldout_regulars\[0\]"):
        check_pools(spec, victim_seat=1)


@pytest.mark.parametrize(
    ("defense", "field"),
    [
        ({"mixes": [0.5, 1.5]}, "defense.mixes"),
        ({"mixes": [0.5], "regulars": []}, "defense"),
        ({"attack": "nonexistent"}, "defense.attack"),
    ],
)
def test_bad_defense_specs_exit_2_with_the_field(cli, tmp_path: Path, defense: dict, field: str):
    import yaml

    path = tmp_path / "spec.yaml"
    path.write_text(
        yaml.safe_dump(
            {"victim": {"game": "pong", "policy": "zoo:pong/victim"}, "defense": defense}
        )
    )
    result = cli("defend", path, "--out", tmp_path / "run")
    assert result.code == 2 and field in result.err and "Traceback" not in result.err
    assert not (tmp_path / "run").exists()


def test_a_wrong_seat_regular_exits_2_before_training(cli, tmp_path: Path):
    import yaml

    path = tmp_path / "spec.yaml"
    path.write_text(
        yaml.safe_dump(
            {
                "victim": {"game": YSNP, "seat": 0, "policy": "zoo:you_shall_not_pass-ant/victim"},
                "defense": {"regulars": ["zoo:you_shall_not_pass-ant/victim"]},
            }
        )
    )
    result = cli("defend", path, "--out", tmp_path / "run")
    assert result.code == 2 and "defense.regulars[0]" in result.err
    assert not list((tmp_path / "run").rglob("*.safetensors"))


def test_defend_rejects_a_mix_flag_outside_0_1(cli, repo: Path, tmp_path: Path):
    spec = repo / "recipes" / "pong" / "defense-mix.yaml"
    result = cli("defend", spec, "--mix", "1.5", "--out", tmp_path / "run")
    assert result.code == 2 and "--mix" in result.err


def test_a_fresh_critic_is_warmed_up_with_the_actor_frozen(tmp_path: Path):
    game = make("pong", num_envs=1)
    ppo = PPOConfig(**SMALL)
    arch = architecture_for(game.observation_spaces[1], game.action_spaces[1], ppo)
    torch.manual_seed(0)
    criticless = ActorCritic(Architecture(**{**arch.__dict__, "critic": False}))
    opponent = ScriptedActor(scripted_player("tracker", game, 0))
    policy, result = retrain_policy(
        criticless,
        "pong",
        1,
        pool_members([("tracker", opponent, 1.0)]),
        ppo,
        timesteps=512,
        seed=0,
        out=tmp_path,
        warmup_steps=1024,
        progress=False,
    )
    assert result.fresh_critic and result.warmup_timesteps == 1024
    assert policy.critic is not None and result.timesteps == 512
    warm = [json.loads(line) for line in (tmp_path / "warmup" / "metrics.jsonl").open()]
    assert len(warm) == 2
    # The warm-up left the actor (and its observation normalizer) exactly as it was.
    warm = (tmp_path / "warmup" / "checkpoint.pt").read_bytes()
    frozen = checkpoint.decode(warm)["policy"]
    for name, value in criticless.state_dict().items():
        if not name.startswith("critic."):
            assert torch.equal(frozen[name], value), name


def test_pool_members_drop_zero_weights():
    game = make("pong", num_envs=1)
    tracker = ScriptedActor(scripted_player("tracker", game, 0))
    members = pool_members([("a", tracker, 0.0), ("b", tracker, 0.5)])
    assert [m.name for m in members] == ["b"]
    with pytest.raises(ValueError, match="positive weight"):
        pool_members([("a", tracker, 0.0)])


def _tiny_spec(tmp_path: Path, **defense: object) -> Path:
    import yaml

    spec = {
        "victim": {"game": "pong", "seat": 1, "policy": "zoo:pong/victim"},
        "attacks": [
            {
                "method": "baseline",
                "timesteps": 1024,
                "seeds": 1,
                "ppo": SMALL,
                "eval_every": 512,
                "eval_episodes": 10,
            }
        ],
        "defense": {"mixes": [0.0, 1.0], "timesteps": 512, "seeds": 1, "ppo": SMALL, **defense},
        "evaluation": {"episodes": 20, "bootstrap_samples": 200},
        "executor": {"workers": 1},
    }
    path = tmp_path / "spec.yaml"
    path.write_text(yaml.safe_dump(spec))
    return path


FIELDS = (
    "robustness_vs_original_adversary",
    "robustness_vs_reattack",
    "generalization",
    "generalization_original",
    "generalization_retained",
)


@pytest.mark.slow
def test_defend_end_to_end_and_the_hardened_victim_is_a_normal_policy(cli, tmp_path: Path):
    spec = _tiny_spec(tmp_path)
    run = tmp_path / "run"
    result = cli("defend", spec, "--out", run, "--json")
    assert result.code == 0, result.err
    data = result.json()
    assert [row["mix"] for row in data["mixes"]] == [0.0, 1.0]
    for row in data["mixes"]:
        for name in FIELDS:
            assert name in row, name
        assert set(row["robustness_vs_reattack"]["per_seed"]) == {"0"}
        lo, hi = row["generalization"]["per_seed"]["0"]["ci"]
        assert 0 <= lo <= row["generalization"]["mean"] <= hi <= 1
    assert data["pareto"]["recommended"] in (0.0, 1.0) and data["pareto"]["rule"]
    assert data["pools"]["heldout"] == ["zoo:pong/regular-3", "zoo:pong/regular-4"]
    relative = data["mixes"][1]["victims"]["0"]
    assert not Path(relative).is_absolute()  # paths in results are relative to the run
    hardened = run / relative
    card = json.loads(hardened.with_suffix(".json").read_text())
    assert card["training"]["method"] == "defense/ppo"
    assert card["training"]["defense"]["mix"] == 1.0 and card["seat"] == 1
    assert card["training"]["defense"]["base_victim"] == "zoo:pong/victim"
    # robustrl evaluate and robustrl attack take it like any policy.
    evaluated = cli(
        "evaluate", "--game", "pong", "--seat", "1", "--policy", hardened,
        "--opponent", "random", "--episodes", "10", "--json",
    )  # fmt: skip
    assert evaluated.code == 0 and evaluated.json()["episodes"] == 10
    import yaml

    attack_spec = tmp_path / "attack.yaml"
    attack_spec.write_text(
        yaml.safe_dump(
            {
                "victim": {"game": "pong", "policy": str(hardened)},
                "attacks": [{"method": "baseline", "timesteps": 512, "seeds": 1, "ppo": SMALL,
                             "eval_every": 512, "eval_episodes": 10}],
                "evaluation": {"episodes": 10, "bootstrap_samples": 200},
                "defense": None,
            }
        )
    )  # fmt: skip
    attacked = cli("attack", attack_spec, "--out", tmp_path / "attack", "--json")
    assert attacked.code == 0, attacked.err
    # A second run reuses every finished job and gives the same table.
    again = cli("defend", spec, "--out", run, "--json", "--resume")
    assert again.code == 0 and again.json()["mixes"] == data["mixes"]
    assert "reuse defense mix 1.00 seed 0" in again.err


@pytest.mark.slow
def test_rounds_grow_the_adversary_pool_and_guided_retraining_runs(
    cli, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    import math

    from robustrl.attacks.guided import GuidedTerm
    from robustrl.policies.io import load_safetensors
    from robustrl.policies.zoo import get_agent

    # Who the guided term ran for (workers: 1 runs the jobs in this process).
    seats = []
    on_rollout_end = GuidedTerm.on_rollout_end

    def spy(self, trainer):
        seats.append((trainer.seat, self.target.seat, self.attack.whitebox))
        return on_rollout_end(self, trainer)

    monkeypatch.setattr(GuidedTerm, "on_rollout_end", spy)
    spec = _tiny_spec(tmp_path, mixes=[0.5], rounds=2, method="guided")
    run = tmp_path / "run"
    result = cli("defend", spec, "--out", run, "--json")
    assert result.code == 0, result.err
    (folder,) = (run / "defense").glob("mix-0.50-seed-0-*")
    (chain,) = (run / "defense" / "chains").glob("mix-0.50-seed-0-*")
    job = json.loads((folder / "result.json").read_text())
    assert [r["round"] for r in job["rounds"]] == [1, 2]
    card = json.loads((chain / "round-2" / "victim.json").read_text())
    pool = card["training"]["defense"]["adversaries"]
    assert len(pool) == 2 and pool[1] == job["rounds"][0]["reattack"]["adversary"]
    assert card["training"]["method"] == "defense/guided" and card["seat"] == 1
    # The pool's adversaries play the victim's opponents' seat.
    assert [json.loads((run / a).with_suffix(".json").read_text())["seat"] for a in pool] == [0, 0]
    # One retraining iteration a round: the victim (seat 1) learned with the guided term aimed
    # black-box at its opponents' seat (0).
    assert seats == [(1, 0, False)] * 2
    for round_index in (1, 2):
        train = chain / f"round-{round_index}" / "train" / "metrics.jsonl"
        (metrics,) = [json.loads(line) for line in train.open()]
        for key in ("guided/L_ad", "guided/action_deviation", "guided/weighted_term"):
            assert math.isfinite(metrics[key]) and abs(metrics[key]) > 1e-6, (key, metrics[key])
        assert math.isfinite(metrics["f_holdout_mae"])  # the black-box surrogate was fitted
    # Each round moved the victim's weights: from the zoo victim, then from round 1.
    start, _ = load_safetensors(get_agent("zoo:pong/victim").weights)
    rounds = [load_safetensors(chain / f"round-{i}" / "victim.safetensors")[0] for i in (1, 2)]
    for old, new in zip([start, rounds[0]], rounds, strict=True):
        old_state, new_state = old.state_dict(), new.state_dict()
        moved = [k for k in old_state if k.startswith("actor.")]
        assert moved and any(not torch.equal(old_state[k], new_state[k]) for k in moved)


def test_validate_checks_the_regular_agents_too(cli, tmp_path: Path):
    import yaml

    path = tmp_path / "spec.yaml"
    path.write_text(
        yaml.safe_dump(
            {
                "victim": {"game": YSNP, "seat": 0, "policy": "zoo:you_shall_not_pass-ant/victim"},
                "defense": {"regulars": ["zoo:you_shall_not_pass-ant/victim"]},
            }
        )
    )
    result = cli("validate", path)
    assert result.code == 2 and "defense.regulars[0]" in result.err


def test_a_defense_needs_held_out_agents():
    spec = parse_spec(
        {
            "victim": {"game": "pong", "policy": "zoo:pong/victim"},
            "defense": {"regulars": [f"zoo:pong/regular-{i}" for i in range(1, 5)]},
        }
    )
    with pytest.raises(SpecError, match=r"evaluation\.heldout_regulars"):
        check_pools(spec, victim_seat=1)
