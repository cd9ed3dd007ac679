"""``robustrl detect`` end to end on pong (a few episodes), the victim's activation features,
and the monitor reloaded from the files the command wrote."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from robustrl.detection.features import FeatureExtractor, actor_activations, layout_for
from robustrl.detection.monitor import Monitor
from robustrl.errors import InputFileError
from robustrl.results import DetectionResult

SPEC = """\
victim:
  game: {id: pong}
  policy: zoo:pong/victim
detection:
  method: density
  episodes: 5
  components: 2
  normal: [zoo:pong/regular-1, tracker]
  adversaries: [random]
evaluation: {heldout_regulars: [zoo:pong/regular-3]}
"""


def _load_example():
    import importlib.util

    path = Path(__file__).resolve().parent.parent / "recipes/scripts/monitor_example.py"
    spec = importlib.util.spec_from_file_location("monitor_example", path)
    module = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(module)
    return module


def _victim():
    from robustrl.games import make
    from robustrl.policies.io import load_policy

    with make("pong", num_envs=3, seed=7) as game:
        loaded = load_policy("zoo:pong/victim", game, 1)
        obs = game.reset(7)[1]
    return loaded.module, obs


def test_activations_are_the_hidden_layers_after_their_activation():
    module, obs = _victim()
    acts = actor_activations(module, obs)
    x = module.normalize(torch.as_tensor(obs, dtype=torch.float32))
    h1 = torch.tanh(module.actor[0](x))
    h2 = torch.tanh(module.actor[2](h1))
    expected = torch.cat([h1, h2], -1).detach().numpy()
    np.testing.assert_allclose(acts, expected, rtol=0, atol=1e-6)
    layout = layout_for("both", 13, module)
    assert layout.dim == 13 + 64 + 64 and layout.blocks[0] == ("observation", 13)
    assert layout_for("activations", 13, module).dim == 128
    assert layout_for("both", 13, None).kind == "observation"  # no network: observation only
    features = FeatureExtractor(layout, module)(obs)
    np.testing.assert_array_equal(features[:, :13], obs.astype(np.float64))
    np.testing.assert_array_equal(features[:, 13:], acts)


def test_detect_writes_its_files_and_the_monitor_reloads_them(cli, tmp_path: Path):
    spec = tmp_path / "detect.yaml"
    spec.write_text(SPEC)
    out = tmp_path / "run"
    result = cli("detect", spec, "--out", out, "--json")
    assert result.code == 0, result.err
    folder = out / "detection"
    for name in ("detector.safetensors", "detector.json", "result.json"):
        assert (folder / name).is_file()
    parsed = DetectionResult.model_validate(result.json())
    roles = {row.opponent: row.role for row in parsed.opponents}
    assert roles == {
        "zoo:pong/regular-1": "normal",
        "tracker": "normal",
        "zoo:pong/regular-3": "heldout_regular",
        "random": "adversary",
    }
    assert parsed.detector.features == "both" and parsed.detector.feature_dim == 141
    assert parsed.detector.fit_episodes == 6 and parsed.detector.test_episodes == 10
    assert parsed.detector.dims == 13  # the observation's width
    adversary = next(r for r in parsed.opponents if r.role == "adversary")
    assert 0.0 <= adversary.auroc <= 1.0 and adversary.episodes == 5
    assert "AUROC" in result.err and "random" in result.err
    # The verdicts after k games: blocks of k of the 5 scored episodes, by the recorded
    # thresholds; none complete for 8 games, so the table shows none.
    thresholds = parsed.detector.game_thresholds
    assert thresholds is not None and sorted(thresholds, key=int) == ["1", "2", "4", "8", "16"]
    verdicts = {v.games: v for v in adversary.games or []}
    assert [verdicts[k].blocks for k in (1, 2, 4, 8)] == [5, 2, 1, 0]
    scores = adversary.episode_scores or []
    assert verdicts[1].flagged == sum(s > thresholds["1"] for s in scores)
    assert adversary.after_games() is None and adversary.after_games(2) is verdicts[2]

    # The monitor loads the victim from the reference it records and computes activations;
    # given activations give the same scores.
    module, obs = _victim()
    monitor = Monitor.load(folder)
    scores, alarms = monitor.update(obs)
    assert scores.shape == alarms.shape == (3,)
    again = Monitor.load(folder, victim=module)
    given, _ = again.update(obs, activations=actor_activations(module, obs))
    assert np.array_equal(scores, given)
    with pytest.raises(InputFileError, match="sha256"):
        Monitor.load(folder, victim="zoo:pong/victim-strong")

    # The example script plays the monitor beside the victim and counts its alarms.
    example = _load_example()
    rows = example.watch(Monitor.load(folder), "random", 2, 400, 11)
    assert len(rows) == 2 and all(r["flagged"] <= r["episodes"] for r in rows)
    assert all(0 < step <= 400 for r in rows for step in r["first_alarms"])
    assert all(len(r["episode_scores"]) == r["episodes"] for r in rows)
    always = example.PlayerWatch(games=1, threshold=-np.inf)
    finished = sum(r["episodes"] for r in rows)
    assert finished > 0 and example.player_verdict(rows, always) == 1
    never = example.PlayerWatch(games=1, threshold=np.inf)
    assert example.player_verdict(rows, never) is None


@pytest.mark.parametrize(
    ("section", "message"),
    [
        ("detection: {fpr: 1.5}", "detection.fpr"),
        ("detection: {episodes: 5, normal: [missing.safetensors]}", "policy file not found"),
        ("detection: {episodes: 5, model: kde}", "detection.model"),
        ("detection: {episodes: 5, dims: 500}", "detection.dims: 500 components asked"),
        ("detection: {episodes: 5, dims: 0}", "detection.dims"),
        (
            "detection: {episodes: 5, calibration: opponents, normal: [random]}",
            "detection.calibration: 'opponents'",
        ),
    ],
)
def test_bad_detection_spec_exits_2(cli, tmp_path: Path, section: str, message: str):
    spec = tmp_path / "bad.yaml"
    spec.write_text("victim: {game: {id: pong}, policy: zoo:pong/victim}\n" + section + "\n")
    out = tmp_path / "run"
    result = cli("detect", spec, "--out", out)
    assert result.code == 2
    assert message in result.err
    assert not out.exists()  # nothing written


def test_adversary_that_does_not_fit_exits_2_before_writing(cli, tmp_path: Path):
    spec = tmp_path / "bad.yaml"
    spec.write_text(
        "victim: {game: {id: pong}, policy: zoo:pong/victim}\n"
        "detection: {episodes: 5, adversaries: [zoo:mpe-simple_push/regular-1]}\n"
    )
    out = tmp_path / "run"
    result = cli("detect", spec, "--out", out)
    assert result.code == 2
    assert "detection.adversaries[0]" in result.err
    assert not out.exists()


def test_detect_refuses_a_foreign_directory(cli, tmp_path: Path):
    spec = tmp_path / "detect.yaml"
    spec.write_text(SPEC)
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("not a run")
    assert cli("detect", spec, "--out", foreign).code == 2
    assert not (foreign / "detection").exists()


@pytest.mark.parametrize("relative", [False, True], ids=["absolute", "relative"])
def test_detect_in_an_audit_run_scores_its_attack_stage_adversaries(
    cli, repo, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, relative: bool
):
    import json
    import shutil

    from robustrl.audit.rundir import open_run_dir
    from robustrl.policies.zoo import get_agent

    out = tmp_path / "audit-run"
    open_run_dir(out).close()  # a marked run directory, as robustrl audit leaves it
    attack = json.loads((repo / "tests/fixtures/results-tiny.json").read_text())["attacks"][0]
    folder = out / "attacks" / attack["label"]
    folder.mkdir(parents=True)
    (folder / "result.json").write_text(json.dumps(attack))
    adversary = out / attack["per_seed"][0]["adversary"]
    adversary.parent.mkdir(parents=True)
    weights = get_agent("pong/regular-2").weights
    shutil.copy(weights, adversary)
    shutil.copy(weights.with_suffix(".json"), adversary.with_suffix(".json"))
    spec = tmp_path / "detect.yaml"
    spec.write_text(SPEC.replace("  adversaries: [random]\n", ""))
    if relative:  # --out relative to the working directory, as a user types it
        monkeypatch.chdir(tmp_path)
    result = cli("detect", spec, "--out", Path("audit-run") if relative else out, "--json")
    assert result.code == 0, result.err
    rows = DetectionResult.model_validate(result.json()).opponents
    found = [r for r in rows if r.role == "adversary"]
    assert [r.label for r in found] == [f"{attack['label']} seed {attack['seeds'][0]}"]
    assert Path(found[0].opponent).resolve() == adversary.resolve()
