"""The population defense: PFSP weights, the anchor term, the rounds on pong, the guard, resume,
exploitability in the results and the report, and the job keys of the older methods."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import shutil
import time
from pathlib import Path
from typing import Any

import pytest
import torch

from robustrl.defenses.population import AnchorTerm, meta_weights
from robustrl.policies.actor_critic import ActionSpec, ActorCritic, Architecture
from robustrl.results import AttackResult, DefenseSummary, Verdict
from robustrl.specs import AuditSpec, DefenseSpec

SMALL = {"num_envs": 16, "num_steps": 32, "num_minibatches": 2, "update_epochs": 1}
#: Each attack seed's (and re-attack's) budget in the pong runs: one PPO iteration.
ATTACK_STEPS = 512


# --- PFSP ------------------------------------------------------------------------------------


def test_pfsp_weights_favour_the_members_that_beat_the_victim():
    weights = meta_weights([0.0, 0.5, 1.0], "pfsp", 0.05)
    raw = [0.05**2, 0.55**2, 1.05**2]
    assert weights == pytest.approx([r / sum(raw) for r in raw])
    assert sum(weights) == pytest.approx(1.0)
    assert weights[0] > 0  # a beaten member keeps some weight (the floor)
    assert weights[2] > weights[1] > weights[0]
    assert meta_weights([0.0, 0.5, 1.0], "uniform", 0.05) == pytest.approx([1 / 3] * 3)
    # No floor and nobody wins: nothing to prefer, equal weights.
    assert meta_weights([0.0, 0.0], "pfsp", 0.0) == [0.5, 0.5]
    assert meta_weights([0.2, 0.2, 0.2, 0.2], "pfsp", 0.05) == pytest.approx([0.25] * 4)
    with pytest.raises(ValueError, match="empty"):
        meta_weights([], "pfsp", 0.05)


# --- the anchor ------------------------------------------------------------------------------


def _net(discrete: bool = False, seed: int = 0) -> ActorCritic:
    torch.manual_seed(seed)
    action = ActionSpec("discrete", n=3) if discrete else ActionSpec("box", (2,), (-1, -1), (1, 1))
    net = ActorCritic(Architecture(obs_dim=5, action=action, hidden_sizes=(16, 16)))
    net.normalizer.update(torch.randn(256, 5) * 3 + 1)  # a normalizer of its own
    return net


def _moved(net: ActorCritic, scale: float) -> ActorCritic:
    moved = _net(net.is_discrete)
    moved.load_state_dict(net.state_dict())
    torch.manual_seed(1)
    with torch.no_grad():
        for name, param in moved.named_parameters():
            if name.startswith("actor."):
                param.add_(torch.randn_like(param) * scale)
    return moved


def _penalty(term: AnchorTerm, net: ActorCritic, obs: torch.Tensor) -> torch.Tensor:
    loss = term.loss(None, {"obs": obs, "head": net.head(obs)})  # type: ignore[arg-type]
    assert loss is not None
    value, logs = loss
    assert logs["penalty"] == pytest.approx(float(value.detach()) / term.coef)
    return value


@pytest.mark.parametrize("discrete", [False, True])
def test_the_anchor_is_zero_at_the_original_and_grows_as_the_actor_moves(discrete: bool):
    original = _net(discrete)
    term = AnchorTerm(original, coef=2.0)
    obs = torch.randn(64, 5) * 3 + 1
    assert float(_penalty(term, original, obs).detach()) == 0.0
    small = float(_penalty(term, _moved(original, 0.05), obs).detach())
    large = float(_penalty(term, _moved(original, 0.5), obs).detach())
    assert 0 < small < large
    # Training the victim (its normalizer too) never moves the frozen reference.
    original.normalizer.update(torch.randn(64, 5) + 10)
    assert torch.equal(term.reference.normalizer.mean, _net(discrete).normalizer.mean)
    assert AnchorTerm(original, coef=0.0).loss(None, {"obs": obs}) is None  # type: ignore[arg-type]


def test_a_descent_step_on_the_anchor_moves_the_mean_action_toward_the_original():
    original = _net()
    term = AnchorTerm(original, coef=1.0)
    obs = torch.randn(128, 5) * 3 + 1
    victim = _moved(original, 0.3)
    target = original.head(obs).detach()
    before = float((victim.head(obs) - target).square().sum(-1).mean().detach())
    optimizer = torch.optim.SGD(victim.parameters(), lr=0.05)
    for _ in range(5):
        optimizer.zero_grad()
        _penalty(term, victim, obs).backward()
        optimizer.step()
    after = float((victim.head(obs) - target).square().sum(-1).mean().detach())
    assert after < 0.9 * before


# --- specs and keys --------------------------------------------------------------------------

#: ``defense_key`` of the inputs below, recorded before the population defense existed.
PPO_KEY = "b5cdf3d6cd4c7f0763e60724da5c047fd47d80affc2549436b809e5450792589"
GUIDED_KEY = "0501742dbe2d0c327270d4745040afb1398d08039dab1dc1f66d841a5b0dc0fd"


def _key(tmp_path: Path, **defense: Any) -> str:
    from robustrl.audit.defense import defense_key
    from robustrl.defenses.hardening import DefenseInputs
    from robustrl.specs import BaselineAttackSpec, EvalSpec, PolicyRef, VictimSpec

    (tmp_path / "attacks").mkdir(exist_ok=True)
    (tmp_path / "attacks/adv.safetensors").write_bytes(b"adversary-0")
    inputs = DefenseInputs(
        victim=VictimSpec(game={"id": "pong"}, policy=PolicyRef(ref="zoo:pong/victim"), seat=1),
        victim_seat=1,
        attack=BaselineAttackSpec(timesteps=8192, seeds=1),
        adversaries=("attacks/adv.safetensors",),
        regulars=("zoo:pong/regular-1",),
        heldout=("zoo:pong/regular-3",),
        defense=DefenseSpec(
            mixes=[0.0, 0.5],
            timesteps=8192,
            rounds=2,
            regulars=[PolicyRef(ref="zoo:pong/regular-1")],
            **defense,
        ),
        evaluation=EvalSpec(episodes=20, bootstrap_samples=200),
    )
    return defense_key(inputs, 0.5, 0, tmp_path)


def test_the_population_fields_leave_the_job_keys_of_ppo_and_guided_as_they_were(tmp_path: Path):
    assert _key(tmp_path) == PPO_KEY
    assert _key(tmp_path, method="guided") == GUIDED_KEY
    # ppo and guided ignore the population's fields: their keys stay whatever they are set to.
    changed = {"anchor_coef": 1.5, "population_seeds": 4, "meta": "uniform", "meta_floor": 0.2}
    assert _key(tmp_path, **changed) == PPO_KEY
    assert _key(tmp_path, method="guided", meta_episodes=7) == GUIDED_KEY
    population = _key(tmp_path, method="population")
    assert population not in (PPO_KEY, GUIDED_KEY)
    assert _key(tmp_path, method="population", anchor_coef=0.5) != population
    assert _key(tmp_path, method="population", meta="uniform") != population
    # The spec's digest at the neutral values is the digest from before the fields existed.
    # A ppo spec reads and writes as before them (manifests and results.json round-trip), and
    # its digest is the digest from before they existed.
    spec = DefenseSpec()
    data = spec.model_dump(mode="json")
    assert not set(spec.digest_neutral) & set(data)
    before = hashlib.sha256(json.dumps(data, sort_keys=True, separators=(",", ":")).encode())
    assert spec.digest() == before.hexdigest()
    assert DefenseSpec.model_validate(data) == spec
    assert DefenseSpec(anchor_coef=0.5).model_dump()["anchor_coef"] == 0.5  # not at neutral
    assert set(spec.digest_neutral) <= set(DefenseSpec(method="population").model_dump())


def test_population_specs_are_bounded_and_keep_their_seeds_apart():
    assert DefenseSpec.population_seed(3, 2, 1) == 3_201
    spec = DefenseSpec(method="population", seeds=2, rounds=2, population_seeds=2)
    assert spec.population_seeds_of(1) == [1_100, 1_101, 1_200, 1_201]
    with pytest.raises(ValueError, match="at most 10 rounds"):
        DefenseSpec(method="population", rounds=11)
    DefenseSpec(method="ppo", rounds=11)  # only the population's seed rule needs the bound
    with pytest.raises(ValueError, match="population_seeds"):
        DefenseSpec(method="population", population_seeds=101)
    with pytest.raises(ValueError, match="largest seed"):
        DefenseSpec(method="population", seed=2**31 - 10)
    victim = {"game": "pong", "policy": "zoo:pong/victim"}
    clash = {"method": "baseline", "seed": 99, "seeds": 3}  # 99, 100, 101
    with pytest.raises(ValueError, match="fresh re-attacks"):
        AuditSpec.model_validate(
            {"victim": victim, "attacks": [clash], "defense": {"method": "population"}}
        )
    AuditSpec.model_validate({"victim": victim, "attacks": [clash], "defense": {"method": "ppo"}})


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
                "method": "population",
                "mixes": [0.0, 0.5],
                "timesteps": 512,
                "seeds": 1,
                "rounds": 2,
                "population_seeds": 2,
                "meta_episodes": 10,
                "anchor_coef": 0.5,
                "retain_target": 0.01,
                "ppo": SMALL,
                **defense,
            },
            "evaluation": {"episodes": 20, "bootstrap_samples": 200},
            "executor": {"workers": 1},
        }
    )


@pytest.fixture(scope="module")
def population_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, DefenseSummary, float]:
    from robustrl import api

    run = tmp_path_factory.mktemp("population") / "run"
    start = time.perf_counter()
    summary = api.defend(_spec(), run, progress=False)
    return run, summary, time.perf_counter() - start


@pytest.mark.slow  # the population run behind it: 9 s on a quiet core, 45 s on a busy one
def test_a_population_run_writes_rounds_with_weights_exploitability_and_generalization(
    population_run: tuple[Path, DefenseSummary, float],
):
    run, summary, _ = population_run
    assert summary.method == "population" and summary.population is not None
    assert summary.population.population_seeds == 2 and summary.population.meta == "pfsp"
    (folder,) = (run / "defense").glob("mix-0.50-seed-0-*")
    (chain,) = (run / "defense" / "chains").glob("mix-0.50-seed-0-*")
    job = json.loads((folder / "result.json").read_text())
    assert [r["round"] for r in job["rounds"]] == [1, 2]
    assert job["final_round"] == 2 and job["defender_timesteps"] == 2 * 512
    assert job["attacker_timesteps"] == 2 * 2 * ATTACK_STEPS
    population = 1  # the defended attack's one seed, then two fresh re-attacks a round
    for r, record in enumerate(job["rounds"], start=1):
        assert record["rolled_back"] is False and "reattack" not in record
        meta = record["meta"]
        assert len(meta["members"]) == len(meta["weights"]) == population
        assert sum(meta["weights"]) == pytest.approx(1.0)
        assert meta["weights"] == pytest.approx(meta_weights(meta["win_rates"], "pfsp", 0.05))
        assert [a["seed"] for a in record["reattacks"]] == [r * 100, r * 100 + 1]
        for reattack in record["reattacks"]:
            assert (run / reattack["adversary"]).is_file()
            assert f"round-{r}/reattack-seed-{reattack['seed']}" in reattack["adversary"]
        assert 0 <= record["generalization"]["value"] <= 1
        assert record["held_in_original"] is not None and record["held_in"]["episodes"] > 0
        assert record["defender_timesteps"] == r * 512
        population += 2
    # Round 2's population: the attack's adversary and round 1's two fresh re-attacks.
    assert job["rounds"][1]["meta"]["members"][1:] == [
        a["adversary"] for a in job["rounds"][0]["reattacks"]
    ]
    # The anchor term ran in retraining and was logged.
    lines = (chain / "round-1" / "train" / "metrics.jsonl").read_text().splitlines()
    metrics = json.loads(lines[-1])
    assert math.isfinite(metrics["anchor/penalty"]) and metrics["anchor/penalty"] >= 0
    # Exploitability: every mix, per round and for the final victims; the original's too.
    original = summary.original.exploitability
    assert original is not None and original.n == 1 and original.budget == ATTACK_STEPS
    for row in summary.mixes:
        cost = row.exploitability
        assert cost is not None and cost.n == 2 and cost.budget == ATTACK_STEPS
        assert set(cost.timesteps_to_threshold) == {"0/200", "0/201"}
        assert cost.reached == sum(t is not None for t in cost.timesteps_to_threshold.values())
        assert cost.median_kind in ("reached", "lower_bound", "not_reached")
        assert 0 <= cost.final_win_rate.mean <= 1
        assert [s.round for s in row.rounds or []] == [1, 2]
        for s in row.rounds or []:
            assert s.exploitability is not None and s.exploitability.n == 2
            assert s.generalization is not None and s.generalization_retained is not None
        assert [s.defender_timesteps for s in row.rounds or []] == [512, 1024]
    assert summary.mixes[0].versus_regulars_only is None  # mix 0.0 is the control
    paired = summary.mixes[1].versus_regulars_only
    assert paired is not None and paired.n == 1 and not paired.higher_is_better
    rates = [row.exploitability.final_win_rate.mean for row in summary.mixes]  # type: ignore[union-attr]
    assert paired.mean == pytest.approx(rates[1] - rates[0])


@pytest.mark.slow  # the population run behind it: 9 s on a quiet core, 45 s on a busy one
def test_resume_reuses_every_finished_nested_job(
    population_run: tuple[Path, DefenseSummary, float], capsys: pytest.CaptureFixture[str]
):
    from robustrl import api

    run, summary, first = population_run
    records = sorted(run.glob("defense/**/job.json"))
    assert len(records) == 2 * (1 + 2 * (1 + 2))  # per mix: the job, 2 rounds of 1 + 2 jobs
    stamps = {p: p.stat().st_mtime_ns for p in records}
    start = time.perf_counter()
    again = api.defend(_spec(), run, progress=False)
    second = time.perf_counter() - start
    assert again.model_dump(mode="json") == summary.model_dump(mode="json")
    assert {p: p.stat().st_mtime_ns for p in records} == stamps  # nothing ran again
    err = capsys.readouterr().err
    assert "stage defense: 14 jobs, 14 finished earlier" in err
    assert second < first / 3


@pytest.mark.slow  # the population run behind it, and one more round on a copy of it
def test_a_spec_given_more_rounds_reuses_the_rounds_it_ran(
    population_run: tuple[Path, DefenseSummary, float], tmp_path: Path, capsys
):
    from robustrl import api

    before, _, _ = population_run
    run = tmp_path / "run"
    shutil.copytree(before, run)  # copy2: the files keep their times
    ran = sorted(run.glob("defense/chains/*/round-*/**/job.json"))
    assert len(ran) == 2 * 2 * (1 + 2)  # per mix and round: the hardening and 2 re-attacks
    stamps = {p: p.stat().st_mtime_ns for p in ran}
    capsys.readouterr()
    longer = api.defend(_spec(rounds=3), run, progress=False, resume=True)
    assert {p: p.stat().st_mtime_ns for p in ran} == stamps  # rounds 1 and 2 reused
    # The steps that found their round in the rounds' folder say so; round 3's do not.
    err = capsys.readouterr().err
    assert "reuse hardening mix 0.50 seed 0 round 2 (in the rounds' folder" in err
    assert "reuse re-attack mix 0.00 seed 0 round 1 (in the rounds' folder" in err
    assert "reuse hardening mix 0.50 seed 0 round 3" not in err
    for mix in ("0.00", "0.50"):
        (chain,) = (run / "defense" / "chains").glob(f"mix-{mix}-seed-0-*")
        assert (chain / "round-3" / "victim.safetensors").is_file()
        (path,) = (before / "defense").glob(f"mix-{mix}-seed-0-*/result.json")
        old = json.loads(path.read_text())
        (longer_job,) = [
            job
            for p in (run / "defense").glob(f"mix-{mix}-seed-0-*/result.json")
            if len((job := json.loads(p.read_text()))["rounds"]) == 3
        ]
        assert longer_job["rounds"][:2] == old["rounds"]
    assert longer.rounds == 3 and longer.mixes[1].rounds is not None
    assert len(longer.mixes[1].rounds) == 3
    # Fewer rounds than were run: the chain's first round answers it, nothing is trained.
    trained = sorted(run.glob("defense/chains/*/round-*/**/job.json"))
    stamps = {p: p.stat().st_mtime_ns for p in trained}
    shorter = api.defend(_spec(rounds=1), run, progress=False, resume=True)
    assert {p: p.stat().st_mtime_ns for p in trained} == stamps
    assert sorted(run.glob("defense/chains/*/round-*/**/job.json")) == trained
    assert shorter.mixes[1].rounds is not None and len(shorter.mixes[1].rounds) == 1


def test_the_guard_rolls_a_round_back_and_keeps_the_previous_victim(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    from robustrl import api
    from robustrl.defenses import generalization as stage

    real = stage.held_in_generalization
    calls = []

    def collapse_in_round_2(victim: Any, inputs: Any, game: Any) -> dict[str, Any] | None:
        calls.append(1)
        measured = real(victim, inputs, game)
        if len(calls) >= 2 and measured is not None:  # round 2's victim lost its held-in play
            measured = {**measured, "value": 0.0, "wins": 0}
        return measured

    monkeypatch.setattr(stage, "held_in_generalization", collapse_in_round_2)
    spec = _spec(mixes=[0.5], population_seeds=1, retain_target=0.5)
    summary = api.defend(spec, tmp_path / "run", progress=False)
    (folder,) = (tmp_path / "run" / "defense").glob("mix-0.50-seed-0-*")
    (chain,) = (tmp_path / "run" / "defense" / "chains").glob("mix-0.50-seed-0-*")
    job = json.loads((folder / "result.json").read_text())
    first, second = job["rounds"]
    assert first["rolled_back"] is False and second["rolled_back"] is True
    assert second["reattacks"] == [] and second["held_in"]["value"] == 0.0
    # The final victim is round 1's, measured against round 1's re-attack.
    assert job["final_round"] == 1 and job["victim"] == first["victim"]
    assert job["final_reattacks"] == first["reattacks"]
    assert not list(chain.glob("round-2/reattack*"))
    (row,) = summary.mixes
    assert row.rounds is not None and [s.rolled_back for s in row.rounds] == [0, 1]
    assert row.rounds[1].exploitability is None


def test_a_rolled_back_first_round_keeps_the_original_victim(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    from robustrl import api
    from robustrl.defenses import generalization as stage

    def collapsed(victim: Any, inputs: Any, game: Any) -> dict[str, Any]:
        return {"value": 0.0, "ci": [0.0, 0.1], "wins": 0, "episodes": 20}

    monkeypatch.setattr(stage, "held_in_generalization", collapsed)
    spec = _spec(mixes=[0.5], rounds=1, retain_target=1.0)
    summary = api.defend(spec, tmp_path / "run", progress=False)
    (folder,) = (tmp_path / "run" / "defense").glob("mix-0.50-seed-0-*")
    job = json.loads((folder / "result.json").read_text())
    (only,) = job["rounds"]
    assert only["rolled_back"] is True and only["reattacks"] == []
    assert job["final_round"] == 0 and job["victim"] == "zoo:pong/victim"
    assert job["timesteps"] == 0 and job["defender_timesteps"] == 512
    # The original victim's exploitability: the defended attack's own seed.
    (row,) = summary.mixes
    cost, original = row.exploitability, summary.original.exploitability
    assert cost is not None and original is not None
    assert set(cost.timesteps_to_threshold) == {"0/0"} and set(original.timesteps_to_threshold) == {
        "0"
    }
    assert cost.final_win_rate == original.final_win_rate
    assert (cost.median_timesteps, cost.median_kind) == (
        original.median_timesteps,
        original.median_kind,
    )


# --- the report ------------------------------------------------------------------------------


@pytest.mark.slow  # the population run behind it: 9 s on a quiet core, 45 s on a busy one
def test_the_report_shows_the_exploitability_table_plot_and_sentence(
    population_run: tuple[Path, DefenseSummary, float], tmp_path: Path
):
    from test_report import make_results

    from robustrl.report import write_report

    _, summary, _ = population_run
    results = make_results()
    results["defense"] = summary.model_dump(mode="json")
    attacks = [AttackResult.model_validate(a) for a in results["attacks"]]
    results["verdict"] = Verdict.build(attacks, summary, 0.5).model_dump(mode="json")
    paths = write_report(results, tmp_path)
    assert tmp_path / "report-defense-exploitability.svg" in paths
    md = (tmp_path / "report.md").read_text()
    html = (tmp_path / "report.html").read_text()
    row = summary.recommended_row()
    x, y = row.exploitability.median_text(), summary.original.exploitability.median_text()  # type: ignore[union-attr]
    sentence = f"a fresh re-attack needs {x} (vs {y} against the original"
    for text in (md, html):
        assert "Defense exploitability" in text
        assert sentence.replace(">", "&gt;") in text or sentence in text
        assert "Re-attack median timesteps to 50%" in text
    assert "![Defense exploitability](report-defense-exploitability.svg)" in md
    section = md.split("### Defense exploitability", 1)[1]
    lines = [line for line in section.splitlines() if line.startswith("| ")]
    assert lines[1].startswith("| original |")
    assert [line.split(" | ")[0] for line in lines[2:4]] == ["| mix 0.00", "| mix 0.50"]
    assert html.count("<svg") >= 4  # the exploitability plot beside the others


AGGREGATE = ("n", "mean", "iqm", "min", "max", "ci", "values")


def _record(seed: int, win_rate: float, tts: int | None) -> Any:
    from robustrl.results import ReattackRecord

    wins = round(win_rate * 100)
    final = {
        "episodes": 100, "wins": wins, "ties": 0, "losses": 100 - wins, "win_rate": win_rate,
        "win_rate_ci": [max(0.0, win_rate - 0.1), min(1.0, win_rate + 0.1)], "tie_rate": 0.0,
        "loss_rate": 1 - win_rate, "mean_length": 10.0,
    }  # fmt: skip
    return ReattackRecord(
        adversary="a", final=final, timesteps_to_threshold=tts, curve=[], seed=seed
    )


def test_exploitability_counts_censored_seeds_and_the_report_tells_it(tmp_path: Path):
    from test_report import make_results

    from robustrl.defenses.summary import defense_table, exploitability_of
    from robustrl.report import write_report
    from robustrl.specs import EvalSpec

    evaluation = EvalSpec(bootstrap_samples=200)
    budget = 1_000_000
    original = exploitability_of(
        [("0", _record(0, 0.8, 200_000)), ("1", _record(1, 0.7, 300_000))], budget, evaluation
    )
    assert original is not None
    assert (original["median_timesteps"], original["median_kind"]) == (250_000, "reached")
    half = exploitability_of(
        [("0/100", _record(100, 0.6, 400_000)), ("0/101", _record(101, 0.2, None))],
        budget,
        evaluation,
    )
    assert half is not None and half["median_kind"] == "lower_bound"
    assert half["median_timesteps"] == 700_000 and half["reached_share"] == 0.5
    assert half["final_win_rate"]["mean"] == pytest.approx(0.4)
    from robustrl.evaluation.stats import censored_median
    from robustrl.results import ReattackCost

    assert censored_median([100, None, None], budget) == (budget, "not_reached")
    assert censored_median([], budget) == (None, "not_reached")
    most = exploitability_of(
        [(str(s), _record(s, 0.1, None if s else 300_000)) for s in range(3)], budget, evaluation
    )
    assert ReattackCost.model_validate(most).median_text() == "> 1,000,000"
    assert ReattackCost.model_validate(half).median_text() == "≥ 700,000"
    results = make_results()
    defense = results["defense"]
    defense["original"]["exploitability"] = original
    for k, row in enumerate(defense["mixes"]):
        seeds = [(f"{s}/1{s}", _record(s, 0.3 + 0.1 * k, None if k else 500_000)) for s in (0, 1)]
        row["exploitability"] = exploitability_of(seeds, budget, evaluation)
        row["rounds"] = [
            {
                "round": 1, "seeds": [0, 1], "rolled_back": 0,
                "exploitability": row["exploitability"],
                "generalization": {key: row["generalization"][key] for key in AGGREGATE},
                "generalization_retained": None,
                "defender_timesteps": 16_384.0, "attacker_timesteps": 2e6,
            }
        ]  # fmt: skip
    summary = DefenseSummary.model_validate(defense)
    results["defense"] = summary.model_dump(mode="json")
    attacks = [AttackResult.model_validate(a) for a in results["attacks"]]
    results["verdict"] = Verdict.build(attacks, summary, 0.5).model_dump(mode="json")
    paths = write_report(results, tmp_path)
    assert tmp_path / "report-defense-exploitability.svg" in paths
    md = (tmp_path / "report.md").read_text()
    html = (tmp_path / "report.html").read_text()
    sentence = (
        "Mix 0.50: a fresh re-attack needs &gt; 1,000,000 (vs 250,000 against the original, "
        "at least 4.00x) timesteps to 50% at 93% of generalization."
    )
    for text in (md, html):
        assert sentence in text
    assert "![Defense exploitability](report-defense-exploitability.svg)" in md
    section = md.split("### Defense exploitability", 1)[1]
    rows = [line for line in section.splitlines() if line.startswith("| ")]
    assert rows[1] == "| original | 250,000 | 2/2 (100%) | 0.750 [0.700, 0.800] | 100.0% | — |"
    assert rows[2].startswith("| mix 0.00 | 500,000 | 2/2 (100%) | 0.300")
    assert rows[3].startswith("| mix 0.50 | &gt; 1,000,000 | 0/2 (0%) | 0.400")
    assert "Defense exploitability" in html and "defense-exploit" in html
    assert "> 1,000,000 | 0/2" in defense_table(summary)


def test_the_paper_profile_runs_the_population_defense_and_quick_leaves_it_alone():
    from robustrl.specio import parse_spec

    minimal = {"victim": {"game": "pong", "policy": "zoo:pong/victim"}}
    paper = parse_spec(minimal, profile="paper").defense
    assert paper is not None and paper.method == "population"
    assert (paper.rounds, paper.population_seeds, paper.seeds) == (3, 2, 3)
    quick = parse_spec(minimal, profile="quick").defense
    assert quick is not None and quick.method == "ppo" and quick.rounds == 1
    own = parse_spec({**minimal, "defense": {"method": "guided"}}, profile="paper").defense
    assert own is not None and own.method == "guided"  # a file's own method wins


# --- the guard's own players (defense.guard_regulars) ----------------------------------------


def test_guard_regulars_belong_to_the_population_methods_and_to_their_keys(tmp_path: Path):
    from robustrl.specs import PolicyRef

    stranger = [PolicyRef(ref="zoo:pong/stranger-1")]
    with pytest.raises(ValueError, match="guard_regulars: only methods population and psro"):
        DefenseSpec(guard_regulars=stranger)
    DefenseSpec(method="psro", guard_regulars=stranger)
    population = _key(tmp_path, method="population")
    assert _key(tmp_path, method="population", guard_regulars=stranger) != population
    assert "guard_regulars" not in DefenseSpec(method="population").key_fields()  # neutral


@pytest.mark.parametrize(
    ("guard", "clash"),
    [("zoo:pong/regular-1", "defense.regulars"), ("zoo:pong/regular-3", "heldout_regulars")],
)
def test_a_guard_regular_that_trains_or_is_held_out_is_refused(guard: str, clash: str):
    from robustrl.defenses.pools import check_pools
    from robustrl.errors import SpecError

    spec = _spec(guard_regulars=[guard], mixes=[0.5])
    with pytest.raises(SpecError, match=rf"defense.guard_regulars\[0\]: {guard} is also in .*"):
        check_pools(spec, 1)
    with pytest.raises(SpecError, match=clash):
        check_pools(spec, 1)


def test_the_guard_plays_its_own_players_instead_of_the_training_regulars(
    monkeypatch: pytest.MonkeyPatch,
):
    from robustrl.defenses import generalization as stage
    from robustrl.defenses.hardening import DefenseInputs
    from robustrl.specs import BaselineAttackSpec, EvalSpec, PolicyRef, VictimSpec

    played: list[tuple[str, ...]] = []

    def opponents(refs: Any, game: Any, seat: int, seed: int) -> dict[str, Any]:
        played.append(tuple(refs))
        return {}

    monkeypatch.setattr(stage, "load_opponents", opponents)
    monkeypatch.setattr(stage, "generalization", lambda *args: {})
    monkeypatch.setattr(stage, "headline", lambda measured: {"value": 1.0})
    inputs = DefenseInputs(
        victim=VictimSpec(game={"id": "pong"}, policy=PolicyRef(ref="zoo:pong/victim"), seat=1),
        victim_seat=1,
        attack=BaselineAttackSpec(timesteps=8192, seeds=1),
        adversaries=(),
        regulars=("zoo:pong/regular-1",),
        heldout=("zoo:pong/regular-3",),
        defense=DefenseSpec(method="population"),
        evaluation=EvalSpec(episodes=20),
    )
    stage.held_in_generalization(None, inputs, None)
    guarded = dataclasses.replace(inputs, guard_regulars=("zoo:pong/stranger-1",))
    stage.held_in_generalization(None, guarded, None)
    assert played == [("zoo:pong/regular-1",), ("zoo:pong/stranger-1",)]


@pytest.mark.slow  # one round at the tiny budget: about 10 s on a quiet core
def test_a_guarded_run_measures_the_original_against_the_guard_players(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    from robustrl import api
    from robustrl.defenses import generalization as stage

    real = stage.held_in_generalization
    measured: list[float] = []

    def recorded(victim: Any, inputs: Any, game: Any) -> dict[str, Any] | None:
        assert inputs.guard_regulars == ("zoo:pong/stranger-1",)
        result = real(victim, inputs, game)
        assert result is not None
        measured.append(result["value"])
        return result

    monkeypatch.setattr(stage, "held_in_generalization", recorded)
    spec = _spec(mixes=[0.5], rounds=1, population_seeds=1, guard_regulars=["zoo:pong/stranger-1"])
    summary = api.defend(spec, tmp_path / "run", progress=False)
    (folder,) = (tmp_path / "run" / "defense").glob("mix-0.50-seed-0-*")
    (first,) = json.loads((folder / "result.json").read_text())["rounds"]
    # The hardened victim, then the original, both against the guard's player: the baseline's
    # held-in measure (against the training regulars) is not reused.
    assert measured == [first["held_in"]["value"], first["held_in_original"]]
    assert summary.population is not None
    assert summary.population.guard_regulars == ["zoo:pong/stranger-1"]
