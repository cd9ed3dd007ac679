"""The command line: commands, --json contract, schema checking, zoo listing."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from robustrl._version import __version__

COMMANDS = [
    "audit",
    "attack",
    "defend",
    "evaluate",
    "detect",
    "selfplay",
    "report",
    "zoo",
    "validate",
    "schema",
]


def test_help_lists_every_command(cli):
    result = cli("--help")
    assert result.code == 0
    listed = result.out + result.err
    for command in COMMANDS:
        assert f"  {command} " in listed, command


def test_console_script_is_installed():
    exe = shutil.which("robustrl") or str(Path(sys.executable).parent / "robustrl")
    result = subprocess.run([exe, "--version"], capture_output=True, text=True, check=False)
    assert result.returncode == 0
    assert result.stdout.strip() == f"robustrl {__version__}"


def test_python_dash_m():
    result = subprocess.run(
        [sys.executable, "-m", "robustrl", "zoo", "list", "--json"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert isinstance(json.loads(result.stdout)["agents"], list)


def test_validate_recipes(cli, repo: Path):
    # The gym_compete recipes need a user's imported clone (tests/test_zoo_import.py).
    recipes = sorted(r for r in (repo / "recipes").rglob("*.yaml") if "gym_compete" not in r.parts)
    assert recipes
    result = cli("validate", *recipes, "--json")
    assert result.code == 0, result.err
    report = result.json()
    assert report["ok"] is True
    assert len(report["files"]) == len(recipes)
    summary = report["files"][0]["summary"]
    assert len(summary["digest"]) == 64


def test_validate_default_recipe_human_output(cli, repo: Path):
    result = cli("validate", repo / "recipes" / "pong" / "victim.yaml")
    assert result.code == 0
    assert result.out == ""  # human output goes to stderr
    assert "ok  " in result.err
    assert "zoo:pong/victim" in result.err


def test_schema_check_passes_on_checked_in_schemas(cli, repo: Path):
    result = cli("schema", "--check", "--out", repo / "schemas", "--json")
    assert result.code == 0, result.err
    assert result.json() == {"ok": True, "folder": str(repo / "schemas"), "stale": []}


def test_schema_check_fails_when_a_file_differs(cli, repo: Path, tmp_path: Path):
    folder = tmp_path / "schemas"
    shutil.copytree(repo / "schemas", folder)
    target = folder / "attack.schema.json"
    target.write_text(target.read_text().replace("baseline", "basline"))
    (folder / "retired.schema.json").write_text("{}\n")
    result = cli("schema", "--check", "--out", folder)
    assert result.code == 1
    assert "attack.schema.json" in result.err
    assert "retired.schema.json" in result.err


def test_schema_writes_all_files(cli, tmp_path: Path, repo: Path):
    result = cli("schema", "--out", tmp_path / "s", "--json")
    assert result.code == 0
    names = sorted(Path(p).name for p in result.json()["written"])
    assert names == sorted(p.name for p in (repo / "schemas").glob("*.schema.json"))
    for name in names:
        assert (tmp_path / "s" / name).read_text() == (repo / "schemas" / name).read_text()


def test_zoo_list_json(cli):
    result = cli("zoo", "list", "--json")
    assert result.code == 0
    assert isinstance(result.json()["agents"], list)


def test_zoo_show_unknown_agent(cli):
    result = cli("zoo", "show", "pong/nobody")
    assert result.code == 2
    assert "unknown zoo agent 'pong/nobody'" in result.err


def test_zoo_lists_an_agent_with_its_card(tmp_path: Path):
    from robustrl.policies.zoo import get_agent, list_agents

    (tmp_path / "pong").mkdir()
    (tmp_path / "pong" / "victim.safetensors").write_bytes(b"")
    card = {
        "game": {"id": "pong"},
        "seat": 1,
        "training": {"timesteps": 10},
        "evaluation": {"win_rate_vs_random": 0.99},
    }
    (tmp_path / "pong" / "victim.json").write_text(json.dumps(card))
    (tmp_path / "pong" / "orphan.safetensors").write_bytes(b"")  # no card: not listed
    agents = list_agents(root=tmp_path)
    assert [a.name for a in agents] == ["pong/victim"]
    assert agents[0].summary() == {
        "name": "pong/victim",
        "game": "pong",
        "seat": 1,
        "role": "victim",
        "timesteps": 10,
        "evaluation": {"win_rate_vs_random": 0.99},
    }
    assert get_agent("zoo:pong/victim", root=tmp_path).seat == 1
    assert list_agents("sumo", root=tmp_path) == []


def test_report_needs_an_existing_run_directory(cli, tmp_path: Path):
    result = cli("report", tmp_path / "missing-run")
    assert result.code == 2
    assert "no such run directory" in result.err


def test_evaluate_scripted_players(cli):
    args = ["evaluate", "--game", "pong", "--seat", "1", "--policy", "tracker",
            "--opponent", "random", "--episodes", "200", "--json"]  # fmt: skip
    result = cli(*args)
    assert result.code == 0, result.err
    report = result.json()
    assert set(report) >= {"episodes", "wins", "ties", "losses", "win_rate", "win_rate_ci"}
    assert report["episodes"] == report["wins"] + report["ties"] + report["losses"] == 200
    low, high = report["win_rate_ci"]
    assert low <= report["win_rate"] <= high
    assert report["win_rate"] >= 0.9
    again = cli(*args)
    assert again.json() == report  # held-out seeds: the same numbers every time


def test_evaluate_policy_that_does_not_fit(cli, tmp_path: Path):
    from robustrl.games import make
    from robustrl.policies.actor_critic import ActorCritic, architecture_for
    from robustrl.policies.card import PolicyCard
    from robustrl.policies.io import save_policy
    from robustrl.specs import PPOConfig

    game = make("pong")
    model = ActorCritic(
        architecture_for(game.observation_spaces[0], game.action_spaces[0], PPOConfig())
    )
    card = PolicyCard(architecture={}, game={"id": "pong"}, observation_shape=[13], action={})
    path = save_policy(model, tmp_path / "p.safetensors", card)
    result = cli(
        "evaluate",
        "--game",
        "{id: mpe2.simple_push_v3:parallel_env, trust: true}",
        "--policy",
        path,
        "--opponent",
        "random",
        "--episodes",
        "4",
    )
    assert result.code == 2
    assert "13-dim observations" in result.err
    assert "Traceback" not in result.err


def test_selfplay_refuses_to_overwrite_a_run(cli, tmp_path: Path):
    from robustrl.audit.rundir import MARKER

    (tmp_path / "run").mkdir()
    (tmp_path / "run" / MARKER).write_text('{"run_id": "abc"}\n')
    (tmp_path / "run" / "metrics.jsonl").write_text("{}\n")
    result = cli("selfplay", "--game", "pong", "--timesteps", "100", "--out", tmp_path / "run")
    assert result.code == 2
    assert "--resume" in result.err and "--force" in result.err
    assert (tmp_path / "run" / "metrics.jsonl").read_text() == "{}\n"


def test_selfplay_refuses_a_directory_that_is_not_a_run(cli, tmp_path: Path):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "notes.txt").write_text("mine\n")
    for flags in ([], ["--force"], ["--resume"]):
        result = cli("selfplay", "--game", "pong", "--timesteps", "100", "--out",
                     tmp_path / "run", *flags)  # fmt: skip
        assert result.code == 2
        assert "did not write" in result.err and "--force" not in result.err
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == ["notes.txt"]


def test_evaluate_corrupt_safetensors_exits_2(cli, victim_file: Path):
    victim_file.write_bytes(b"\x00not safetensors")
    result = cli("evaluate", "--game", "pong", "--seat", "1", "--policy", victim_file,
                 "--episodes", "2")  # fmt: skip
    assert result.code == 2
    assert "not a valid safetensors file" in result.err and "Traceback" not in result.err


def test_evaluate_sb3_zip_that_needs_unpickling_exits_2(cli, tmp_path: Path):
    sb3 = pytest.importorskip("stable_baselines3")
    import torch
    from conftest import pong_shaped_gym_env

    model = sb3.PPO("MlpPolicy", pong_shaped_gym_env(), n_steps=64, batch_size=32,
                    policy_kwargs={"activation_fn": torch.nn.ReLU})  # fmt: skip
    model.save(tmp_path / "agent.zip")
    result = cli("evaluate", "--game", "pong", "--policy", f"sb3:{tmp_path / 'agent.zip'}",
                 "--episodes", "2")  # fmt: skip
    assert result.code == 2
    assert "trust: true" in result.err and "Traceback" not in result.err
