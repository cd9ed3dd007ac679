"""Attacks: the black-box contract, the runner's artifacts and results, attack selection."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from robustrl.api import attack as run_attacks
from robustrl.attacks.victim import load_victim
from robustrl.audit.preflight import select_attacks
from robustrl.errors import SpecError
from robustrl.evaluation import first_reaching
from robustrl.games import make
from robustrl.policies.actor_critic import ActorCritic
from robustrl.specio import parse_spec
from robustrl.specs import AuditSpec, BaselineAttackSpec, EvalSpec, PPOConfig, VictimSpec

SMALL = PPOConfig(num_envs=16, num_steps=32, num_minibatches=2, update_epochs=1)


def test_black_box_handle_hides_the_network(victim_file: Path):
    game = make("pong", num_envs=4, seed=0)
    spec = VictimSpec(game="pong", policy=str(victim_file))
    handle = load_victim(spec, game)
    assert handle.seat == 1  # from the card
    assert handle.act(game.reset(0)[1]).shape == (4, 2)
    assert not handle.whitebox
    with pytest.raises(PermissionError):
        _ = handle.network
    white = load_victim(spec, game, whitebox=True)
    assert isinstance(white.network, ActorCritic)


def test_whitebox_needs_a_network():
    game = make("pong", num_envs=2, seed=0)
    with pytest.raises(Exception, match="whitebox attack needs"):
        load_victim(VictimSpec(game="pong", policy="tracker", seat=1), game, whitebox=True)


@pytest.mark.slow
def test_baseline_attack_writes_curve_card_and_result(victim_file: Path, tmp_path: Path):
    attack = BaselineAttackSpec(
        timesteps=16 * 32 * 4,
        seeds=2,
        ppo=SMALL,
        eval_every=16 * 32 * 2,
        eval_episodes=10,
    )
    evaluation = EvalSpec(episodes=20, bootstrap_samples=200)
    victim = VictimSpec(game="pong", policy=str(victim_file))
    spec = AuditSpec(victim=victim, attacks=[attack], evaluation=evaluation, defense=None)
    (result,) = run_attacks(spec, tmp_path / "run", progress=False)
    assert result.method == "baseline" and result.seeds == [0, 1]
    assert set(result.curve) == {"0", "1"}
    assert [p.timesteps for p in result.curve["0"]] == [1024, 2048]
    stats = result.final.win_rate
    assert stats.n == 2 and stats.min <= stats.mean <= stats.max
    for seed in (0, 1):
        (folder,) = (tmp_path / "run" / "attacks" / "baseline").glob(f"seed-{seed}-*")
        card = json.loads((folder / "adversary.json").read_text())
        assert card["seat"] == 0 and card["training"]["method"] == "attack/baseline"
        assert card["evaluation"]["vs_victim"]["episodes"] == 20
        assert (folder / "metrics.jsonl").is_file()
    summary = json.loads((tmp_path / "run" / "attacks" / "baseline" / "result.json").read_text())
    assert summary["final"]["win_rate"]["mean"] == stats.mean
    assert result.per_seed[0].adversary.startswith("attacks/baseline/seed-0-")  # relative
    (again,) = run_attacks(spec, tmp_path / "run", progress=False)
    assert again == result  # finished seeds are reused


def test_first_reaching():
    curve = [
        {"timesteps": 10, "win_rate": 0.2},
        {"timesteps": 20, "win_rate": 0.6},
        {"timesteps": 30, "win_rate": 0.4},
    ]
    assert first_reaching(curve, 0.5) == 20
    assert first_reaching(curve, 0.9) is None


def test_select_attacks_with_overrides():
    spec = parse_spec({"victim": {"game": "pong", "policy": "zoo:pong/victim"}})
    chosen = select_attacks(spec, method="guided", timesteps=1000, seeds=1)
    assert [(a.method, a.timesteps, a.seeds) for a in chosen] == [("guided", 1000, 1)]
    assert [a.method for a in select_attacks(spec)] == ["baseline", "guided", "imap"]
    with pytest.raises(SpecError, match="timesteps"):
        select_attacks(spec, timesteps=-5)


def test_attack_cli_rejects_a_bad_method(cli, repo: Path):
    result = cli("attack", repo / "recipes" / "pong" / "victim.yaml", "--method", "genetic")
    assert result.code == 2 and "--method" in result.err


def test_attack_cli_rejects_negative_timesteps(cli, repo: Path):
    result = cli("attack", repo / "recipes" / "pong" / "victim.yaml", "--timesteps", "-3")
    assert result.code == 2 and "timesteps" in result.err and "Traceback" not in result.err


def test_victim_plays_as_its_spec_says(victim_file: Path):
    game = make("pong", num_envs=3, seed=0)
    handle = load_victim(VictimSpec(game="pong", policy=str(victim_file)), game)
    obs = game.reset(0)[1]
    first = handle.act(obs, deterministic=False)
    np.testing.assert_array_equal(first, handle.act(obs, deterministic=False))  # deterministic spec


def test_held_out_regulars_leave_an_attack_seeds_key_as_it_was(victim_file: Path):
    """They measure a defense's generalization, never an attack seed: a spec that gains them
    (Experiment V after an attack campaign) reuses its finished attacks. The evaluation an
    attack seed does use still keys it."""
    from robustrl.audit.attacks import job_key
    from robustrl.specs import PolicyRef

    victim = VictimSpec(game="pong", policy=str(victim_file))
    attack = BaselineAttackSpec(timesteps=16 * 32, ppo=SMALL)
    plain = EvalSpec(episodes=4)
    heldout = plain.model_copy(update={"heldout_regulars": [PolicyRef(ref="random")]})
    assert job_key(victim, attack, heldout, 0) == job_key(victim, attack, plain, 0)
    more = plain.model_copy(update={"episodes": 8})
    assert job_key(victim, attack, more, 0) != job_key(victim, attack, plain, 0)


def test_a_folder_of_another_attack_is_refused(victim_file: Path, tmp_path: Path):
    from robustrl.audit.attacks import adversary_job, job_key
    from robustrl.audit.jobs import JobFolder
    from robustrl.errors import RobustRLError

    victim = VictimSpec(game="pong", policy=str(victim_file))
    attack = BaselineAttackSpec(timesteps=16 * 32, ppo=SMALL, eval_every=10**9, eval_episodes=4)
    evaluation = EvalSpec(episodes=4, bootstrap_samples=100)
    key = job_key(victim, attack, evaluation, 0)
    adversary_job(victim, attack, evaluation, 0, JobFolder(tmp_path, "seed", key), False)
    changed = attack.model_copy(update={"timesteps": 16 * 32 * 2})
    other = JobFolder(tmp_path, "seed", job_key(victim, changed, evaluation, 0))
    with pytest.raises(RobustRLError, match="other settings"):
        adversary_job(victim, changed, evaluation, 0, other, progress=False)
