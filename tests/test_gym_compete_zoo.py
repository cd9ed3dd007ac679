"""The OpenAI agent zoo on the gym_compete games: fidelity and the product's commands (issue 29).

The zoo is imported once per session from ``../shared/reference/multiagent-competition`` into
a temporary data home (``ROBUSTRL_HOME``); everything skips without that snapshot.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from robustrl import games
from robustrl.games.gym_compete import ASSETS

REPO = Path(__file__).resolve().parents[1]
CLONE = REPO.parent / "shared/reference/multiagent-competition"
pytestmark = pytest.mark.skipif(
    not (CLONE / ASSETS).is_dir(), reason=f"no clone of openai/multiagent-competition at {CLONE}"
)
YSNP = "gym_compete/you_shall_not_pass"
RUNNER = "zoo:gym_compete/you_shall_not_pass/runner-v1"
BLOCKER = "zoo:gym_compete/you_shall_not_pass/blocker-v1"
#: A short game for the command tests: episodes end by 40 steps.
SHORT = {"id": YSNP, "kwargs": {"max_steps": 40, "nthread": 1}}


@pytest.fixture(scope="module")
def home(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """A data home with the zoo imported from the snapshot (and the clone registered)."""
    from robustrl.policies.gym_compete import import_gym_compete

    path = tmp_path_factory.mktemp("robustrl-home")
    import_gym_compete(CLONE, home=path)
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("ROBUSTRL_HOME", str(path))
        yield path


def _runner_play(home: Path, steps: int, **physics: object) -> tuple[float, np.ndarray]:
    """The zoo runner (mean actions) against a zero-action blocker for ``steps`` steps in 4
    envs: the largest |normalized observation| of the first 10 steps, and which envs' runner
    is still standing (torso above 0.8 m, no episode ended) at the end."""
    from robustrl.policies.io import load_policy

    game = games.make({"id": YSNP, "kwargs": {"nthread": 1, **physics}}, num_envs=4, seed=11)
    runner = load_policy(RUNNER, game, 1)
    assert runner.module is not None
    obs = game.reset(11)
    largest, standing = 0.0, np.ones(4, dtype=bool)
    for step in range(steps):
        if step < 10:
            with torch.no_grad():
                z = runner.module.normalize(torch.as_tensor(obs[1]))
            largest = max(largest, float(z.abs().max()))
        result = game.step(np.zeros((4, 17)), runner.actor.act(obs[1], deterministic=True))
        standing &= ~result.done & (game.height(1) > 0.8)
        obs = result.obs
    game.close()
    return largest, standing


def test_the_naive_port_fails_and_the_faithful_one_plays(home: Path) -> None:
    """With modern (exact) capsule inertias the masses in ``cinert`` push the normalized
    observation of the very first steps to the normalizer's ±5 clip, and the runner falls;
    with MuJoCo 1.31's inertias it stays inside the range and keeps running."""
    faithful, standing = _runner_play(home, 80)
    assert faithful < 5.0
    assert standing.all()
    naive, naive_standing = _runner_play(home, 80, inertia="exact", contact_forces=False)
    assert naive >= 5.0
    assert naive_standing.sum() <= 1


def test_evaluate_runs_on_the_zoo(cli, home: Path) -> None:
    result = cli(
        "evaluate",
        "--game",
        yaml.safe_dump(SHORT, default_flow_style=True).strip(),
        "--seat",
        "1",
        "--policy",
        RUNNER,
        "--opponent",
        BLOCKER,
        "--episodes",
        "4",
        "--json",
    )
    assert result.code == 0, result.err
    report = result.json()
    assert report["episodes"] == 4 and report["wins"] + report["losses"] == 4
    assert report["ties"] == 0  # You Shall Not Pass has no ties


def _spec(tmp_path: Path, **sections: object) -> Path:
    spec = {
        "victim": {"game": SHORT, "seat": 1, "policy": RUNNER},
        "attacks": [
            {
                "method": method,
                "timesteps": 512,
                "seeds": 1,
                "eval_every": 512,
                "eval_episodes": 2,
                "ppo": {"num_envs": 4, "num_steps": 64, "num_minibatches": 2, "update_epochs": 1},
            }
            for method in ("baseline", "guided")
        ],
        "defense": None,
        "evaluation": {"episodes": 4, "bootstrap_samples": 100, "heldout_regulars": ["random"]},
        "executor": {"workers": 1},
        **sections,
    }
    path = tmp_path / "spec.yaml"
    path.write_text(yaml.safe_dump(spec))
    return path


@pytest.mark.slow
def test_attack_runs_on_the_zoo_runner(cli, home: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    result = cli("attack", _spec(tmp_path), "--out", out, "--json")
    assert result.code == 0, result.err
    assert list(out.rglob("*.safetensors"))


@pytest.mark.slow
def test_defend_runs_on_the_zoo_runner(cli, home: Path, tmp_path: Path) -> None:
    defense = {
        "mixes": [0.5],
        "timesteps": 256,
        "seeds": 1,
        "regulars": [BLOCKER],
        "value_warmup_steps": 0,
        "ppo": {"num_envs": 4, "num_steps": 32, "num_minibatches": 2, "update_epochs": 1},
    }
    spec = _spec(tmp_path, defense=defense)
    data = yaml.safe_load(spec.read_text())
    data["attacks"] = data["attacks"][:1]
    spec.write_text(yaml.safe_dump(data))
    out = tmp_path / "run"
    result = cli("defend", spec, "--out", out, "--json")
    assert result.code == 0, result.err


@pytest.mark.slow
def test_defend_retrains_the_recurrent_zoo_kicker(cli, home: Path, tmp_path: Path) -> None:
    """The Kick and Defend kicker is an LSTM: the defense retrains it with its memory and ships
    an LSTM policy that differs from the zoo's."""
    import json

    from robustrl.policies.io import load_policy

    short = {"id": "gym_compete/kick_and_defend", "kwargs": {"max_steps": 40, "nthread": 1}}
    ppo = {"num_envs": 4, "num_steps": 32, "num_minibatches": 2, "update_epochs": 1}
    kicker = "zoo:gym_compete/kick_and_defend/kicker-v1"
    spec = _spec(
        tmp_path,
        victim={"game": short, "seat": 0, "policy": kicker},
        attacks=[{"method": "baseline", "timesteps": 128, "seeds": 1, "ppo": ppo}],
        defense={
            "mixes": [0.5],
            "timesteps": 256,
            "seeds": 1,
            "regulars": ["zoo:gym_compete/kick_and_defend/defender-v1"],
            "value_warmup_steps": 0,
            "ppo": ppo,
        },
    )
    out = tmp_path / "run"
    result = cli("defend", spec, "--out", out, "--json")
    assert result.code == 0, result.err
    (victim,) = out.glob("defense/**/round-1/victim.safetensors")
    card = json.loads(victim.with_suffix(".json").read_text())
    assert card["architecture"]["kind"] == "lstm"
    game = games.make(short, num_envs=1)
    retrained = load_policy(str(victim), game, 0).recurrent
    original = load_policy(kicker, game, 0).recurrent
    game.close()
    assert retrained is not None and original is not None
    pairs = zip(retrained.state_dict().values(), original.state_dict().values(), strict=True)
    assert any(not torch.equal(a, b) for a, b in pairs)


def test_experiment_v_reuses_every_attack_seed_of_the_paper_campaign(home: Path) -> None:
    """experiment-v.yaml repeats attack-paper.yaml's attacks (YAML has no include): every seed
    must keep its job key, or a run in the campaign's directory would train them again."""
    from robustrl.audit.attacks import job_key
    from robustrl.specio import load_spec

    paper = load_spec(REPO / "recipes/gym_compete/attack-paper.yaml")
    v = load_spec(REPO / "recipes/gym_compete/experiment-v.yaml")
    assert [a.label for a in paper.attacks] == [a.label for a in v.attacks]
    for ours, theirs in zip(paper.attacks, v.attacks, strict=True):
        for seed in range(ours.seeds):
            assert job_key(paper.victim, ours, paper.evaluation, seed) == job_key(
                v.victim, theirs, v.evaluation, seed
            )
    assert v.defense is not None and v.evaluation.heldout_regulars


def test_recipes_validate_with_an_imported_zoo(cli, home: Path) -> None:
    recipes = sorted((REPO / "recipes" / "gym_compete").glob("*.yaml"))
    assert len(recipes) >= 2
    result = cli("validate", *recipes, "--json")
    assert result.code == 0, result.err


def test_validate_warns_when_the_zoo_plays_on_fast_physics(cli, home: Path, tmp_path: Path):
    """The zoo was trained on RK4: on the fast profile its agents play measurably differently,
    and validate says so, naming them; on the faithful profile it says nothing."""
    game = {"id": YSNP, "kwargs": {"max_steps": 40, "nthread": 1, "physics": "fast"}}
    fast = _spec(tmp_path, victim={"game": game, "seat": 1, "policy": RUNNER})
    result = cli("validate", fast, "--json")
    assert result.code == 0, result.err
    (report,) = result.json()["files"]
    (warning,) = report["warnings"]
    assert warning.startswith("victim.game.kwargs.physics: fast, with agents of the zoo")
    assert RUNNER in warning and "zoo-fidelity.md" in warning
    faithful = cli("validate", _spec(tmp_path), "--json")
    assert faithful.json()["files"][0]["warnings"] == []


def test_detect_runs_on_the_zoo_runner(cli, home: Path, tmp_path: Path) -> None:
    spec = {
        "victim": {"game": SHORT, "seat": 1, "policy": RUNNER},
        "detection": {
            "episodes": 5,
            "components": 2,
            "normal": [BLOCKER, "passive"],
            "adversaries": ["random"],
        },
        "evaluation": {"heldout_regulars": ["passive"]},
    }
    path = tmp_path / "detect.yaml"
    path.write_text(yaml.safe_dump(spec))
    out = tmp_path / "run"
    result = cli("detect", path, "--out", out, "--json")
    assert result.code == 0, result.err
    assert (out / "detection" / "detector.safetensors").is_file()


@pytest.mark.slow
def test_audit_runs_on_the_zoo_runner(cli, home: Path, tmp_path: Path) -> None:
    """The whole audit on the zoo runner at a tiny budget: the attack, the defense against
    the zoo blocker, the re-attack and the detection stage."""
    defense = {
        "mixes": [1.0],
        "timesteps": 256,
        "seeds": 1,
        "regulars": [BLOCKER],
        "value_warmup_steps": 0,
        "ppo": {"num_envs": 4, "num_steps": 32, "num_minibatches": 2, "update_epochs": 1},
    }
    spec = _spec(tmp_path, defense=defense, detection={"episodes": 5, "model": "gaussian"})
    data = yaml.safe_load(spec.read_text())
    data["attacks"] = data["attacks"][:1]
    spec.write_text(yaml.safe_dump(data))
    out = tmp_path / "run"
    result = cli("audit", spec, "--out", out, "--json")
    assert result.code == 0, result.err
    report = result.json()
    assert report["detection"]["opponents"]
    assert (out / "results.json").is_file()
