"""The error contract: every class of bad input exits 2, names the field or file, no traceback."""

from __future__ import annotations

from pathlib import Path

import pytest

GOOD_VICTIM = "victim:\n  game: pong\n  seat: 1\n  policy: zoo:pong/victim\n"

# (case id, file content, fragments the message must contain)
BAD_SPECS: list[tuple[str, str | bytes, list[str]]] = [
    (
        "unclosed-bracket",
        "victim:\n  game: pong\n  policy: [zoo:pong/victim\n",
        ["malformed YAML", "bad.yaml:4:1"],
    ),
    (
        "bad-indentation",
        "victim:\n  game: pong\n policy: zoo:pong/victim\n",
        ["malformed YAML", "bad.yaml:3:"],
    ),
    (
        "duplicate-key",
        "victim:\n  game: pong\n  seat: 1\n  seat: 0\n  policy: zoo:pong/victim\n",
        ["duplicate key 'seat'", "line 3"],
    ),
    ("empty-file", "", ["bad.yaml", "empty"]),
    ("top-level-list", "- victim: {}\n", ["bad.yaml", "expected a mapping"]),
    ("missing-victim", "attacks: [{method: baseline}]\n", ["victim", "required field is missing"]),
    (
        "victim-not-nested",
        "game: pong\npolicy: zoo:pong/victim\n",
        ["put its keys under a 'victim:'"],
    ),
    (
        "unknown-top-key",
        GOOD_VICTIM + "attack: [{method: guided}]\n",
        ["bad.yaml:5:1", "unknown key 'attack'", "did you mean 'attacks'"],
    ),
    (
        "unknown-nested-key",
        "victim:\n  game: pong\n  sead: 1\n  policy: zoo:pong/victim\n",
        ["victim.sead", "did you mean 'seat'"],
    ),
    (
        "unknown-ppo-key",
        GOOD_VICTIM + "attacks:\n  - ppo: {learning_rat: 0.001}\n",
        ["attacks[0].ppo.learning_rat", "did you mean 'learning_rate'"],
    ),
    (
        "wrong-type",
        GOOD_VICTIM + "attacks:\n  - {seeds: three}\n",
        ["bad.yaml:6:13", "attacks[0].seeds", "valid integer"],
    ),
    (
        "bad-norm",
        GOOD_VICTIM + "attacks:\n  - {method: baseline}\n  - {method: guided, norm: l3}\n",
        ["bad.yaml:7:28", "attacks[1].norm", "'l3'"],
    ),
    (
        "bad-explainer",
        GOOD_VICTIM + "attacks:\n  - {method: guided, explainer: shap}\n",
        ["attacks[0].explainer", "'shap'"],
    ),
    (
        "negative-timesteps",
        GOOD_VICTIM + "attacks:\n  - {timesteps: -100}\n",
        ["attacks[0].timesteps", "greater than 0"],
    ),
    (
        "mix-above-one",
        GOOD_VICTIM + "defense: {mixes: [0.5, 1.5]}\n",
        ["bad.yaml:5:24", "defense.mixes[1]", "less than or equal to 1"],
    ),
    (
        "empty-regular-pool",
        GOOD_VICTIM + "defense: {mixes: [0.5], regulars: []}\n",
        ["defense", "regulars is empty"],
    ),
    (
        "unknown-game",
        "victim:\n  game: chess\n  policy: zoo:pong/victim\n",
        ["victim.game.id", "unknown game 'chess'"],
    ),
    ("bad-seat", "victim:\n  game: pong\n  seat: 2\n  policy: zoo:pong/victim\n", ["victim.seat"]),
    (
        "missing-policy-file",
        "victim:\n  game: pong\n  policy: weights/victim.safetensors\n",
        ["bad.yaml:3:11", "victim.policy", "not found", "victim.safetensors"],
    ),
    (
        "python-untrusted",
        "victim:\n  game: pong\n  policy: python:mypkg.agents:make\n",
        ["victim.policy", "trust: true"],
    ),
    (
        "pickle-untrusted",
        "victim:\n  game: pong\n  policy: {ref: agent.pkl}\n",
        ["victim.policy", "pickle", "trust: true"],
    ),
    (
        "unknown-policy-format",
        "victim:\n  game: pong\n  policy: agent.bin\n",
        ["victim.policy.ref", "unrecognised policy reference"],
    ),
    (
        "malformed-zoo-ref",
        "victim:\n  game: pong\n  policy: zoo:pong\n",
        ["victim.policy.ref", "zoo:GAME/NAME"],
    ),
    (
        "sb3-not-zip",
        "victim:\n  game: pong\n  policy: sb3:agent.tar\n",
        ["victim.policy.ref", ".zip"],
    ),
    (
        "whitebox-baseline",
        GOOD_VICTIM + "attacks:\n  - {method: baseline, whitebox: true}\n",
        ["attacks[0]", "whitebox only applies"],
    ),
    (
        "duplicate-attacks",
        GOOD_VICTIM + "attacks:\n  - {method: baseline}\n  - {method: baseline}\n",
        ["attacks", "share the label 'baseline'"],
    ),
    (
        "address-without-ray",
        GOOD_VICTIM + "executor: {kind: local, address: auto}\n",
        ["executor", "address only applies"],
    ),
    ("bad-profile", GOOD_VICTIM + "profile: huge\n", ["profile", "'huge'"]),
    (
        "bad-report-format",
        GOOD_VICTIM + "report: {formats: [pdf]}\n",
        ["report.formats[0]", "'pdf'"],
    ),
    (
        "slices-on-builtin",
        "victim:\n  game: {id: pong, obs_slices: {opponent: [4, 8]}}\n  policy: zoo:pong/victim\n",
        ["victim.game", "only for external games"],
    ),
    (
        "explainer-without-opponent-slice",
        "victim:\n  game: {id: mpe2.simple_push_v3:parallel_env, trust: true}\n  seat: 0\n"
        "  policy: random\n"
        "attacks:\n  - {method: guided, explainer: gradient}\ndefense: null\n",
        ["attacks[0].explainer", "names no 'opponent' slice"],
    ),
    ("not-utf8", b"victim:\n  game: \xff\xfe\n", ["bad.yaml", "cannot read"]),
]


@pytest.mark.parametrize(
    ("content", "fragments"), [c[1:] for c in BAD_SPECS], ids=[c[0] for c in BAD_SPECS]
)
def test_bad_spec_exits_2_with_named_field(cli, tmp_path: Path, monkeypatch, content, fragments):
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "bad.yaml"
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    before = path.read_bytes()
    for command in (["validate", "bad.yaml"], ["audit", "bad.yaml"]):
        result = cli(*command)
        assert result.code == 2, (command, result.err)
        assert "Traceback" not in result.err
        for fragment in fragments:
            assert fragment in result.err, (fragment, result.err)
    assert path.read_bytes() == before, "a bad spec must not be modified"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.yaml"], "nothing may be written"


def test_the_table_covers_at_least_15_bad_files():
    assert len(BAD_SPECS) >= 15


@pytest.mark.parametrize("command", ["validate", "audit", "attack", "defend"])
def test_missing_spec_file(cli, tmp_path: Path, command):
    missing = tmp_path / "nope.yaml"
    result = cli(command, missing)
    assert result.code == 2
    assert f"{missing}: file not found" in result.err
    assert "Traceback" not in result.err


def test_directory_as_spec(cli, tmp_path: Path):
    result = cli("validate", tmp_path)
    assert result.code == 2
    assert "is a directory" in result.err


def test_json_error_object_on_stdout(cli, tmp_path: Path):
    path = tmp_path / "bad.yaml"
    path.write_text(GOOD_VICTIM + "attacks:\n  - {method: guided, norm: l3}\n")
    result = cli("audit", path, "--json")
    assert result.code == 2
    error = result.json()["error"]
    assert error["type"] == "SpecError"
    assert error["exit_code"] == 2
    assert any("attacks[0].norm" in problem for problem in error["problems"])


def test_validate_reports_every_file_and_fails_if_any_is_bad(cli, tmp_path: Path, repo: Path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(GOOD_VICTIM + "attacks:\n  - {method: guided, norm: l3}\n")
    good = repo / "recipes" / "pong" / "victim.yaml"
    result = cli("validate", good, bad, "--json")
    assert result.code == 2
    files = result.json()["files"]
    assert [f["ok"] for f in files] == [True, False]
    assert "attacks[0].norm" in files[1]["problems"][0]


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["evaluate", "--game", "pongg", "--policy", "zoo:pong/victim"], "--game: unknown game"),
        (["evaluate", "--game", "pong", "--policy", "agent.bin"], "--policy: unrecognised"),
        (["evaluate", "--game", "pong", "--policy", "python:m:f"], "--policy:"),
        (["evaluate", "--game", "pong", "--seat", "3", "--policy", "random"], "--seat"),
        (
            ["selfplay", "--game", "chess", "--timesteps", "10", "--out", "x"],
            "--game: unknown game",
        ),
        (["audit", "recipes/pong/victim.yaml", "--profile", "huge"], "--profile"),
        (["validate", "--bogus-flag", "x.yaml"], "No such option"),
    ],
)
def test_bad_command_line_values(cli, repo: Path, monkeypatch, args, fragment):
    monkeypatch.chdir(repo)
    result = cli(*args)
    assert result.code == 2
    assert fragment in result.err
    assert "Traceback" not in result.err


def test_internal_error_exits_1_without_traceback(cli, monkeypatch, repo: Path):
    import robustrl.specio

    def explode(*args, **kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(robustrl.specio, "load_spec", explode)
    spec = repo / "recipes" / "pong" / "victim.yaml"
    result = cli("validate", spec)
    assert result.code == 1
    assert "internal error: RuntimeError: boom" in result.err
    assert "Traceback" not in result.err
    debug = cli("--debug", "validate", spec)
    assert debug.code == 1
    assert "Traceback" in debug.err
