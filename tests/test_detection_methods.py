"""The detection methods beyond the density: value surprise, opponent competence, the
likelihood ratio against a broad background and the discriminator, on synthetic features."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from robustrl.detection.detector import fit_detector, load_detector
from robustrl.detection.features import (
    COMPETENCE_LAYOUT,
    VALUE_LAYOUT,
    FeatureLayout,
    action_nll,
    critic_values,
)
from robustrl.detection.metrics import auroc
from robustrl.detection.monitor import Monitor
from robustrl.errors import InputFileError
from robustrl.policies.actor_critic import ActionSpec, ActorCritic, Architecture

OBS2 = FeatureLayout("observation", (("observation", 2),))


def _gaussian(rng: np.random.Generator, center: tuple[float, float], n: int, steps: int = 40):
    return [rng.normal(center, 1.0, size=(steps, 2)) for _ in range(n)]


def _mean_scores(detector, episodes) -> np.ndarray:
    return np.array([detector.step_scores(e).mean() for e in episodes])


def _network(seed: int = 0) -> ActorCritic:
    torch.manual_seed(seed)
    arch = Architecture(
        obs_dim=3, action=ActionSpec("box", (2,), (-1.0, -1.0), (1.0, 1.0)), hidden_sizes=(8,)
    )
    return ActorCritic(arch)


# -- value surprise ---------------------------------------------------------------------------


def _values(rng: np.random.Generator, collapse: bool, steps: int = 60) -> np.ndarray:
    """A confident victim (value near 0.8); ``collapse``: it falls to -1 in the second half."""
    v = 0.8 + 0.05 * rng.standard_normal(steps)
    if collapse:
        v[steps // 2 :] = np.linspace(0.8, -1.0, steps - steps // 2)
    return v[:, None]


def test_value_surprise_flags_a_collapse_and_streams_like_offline():
    rng = np.random.default_rng(0)
    normal = [_values(rng, False) for _ in range(80)]
    detector = fit_detector(
        normal[:40], normal[40:60], normal[60:], VALUE_LAYOUT, method="value_surprise", fpr=0.05
    )
    fresh = [_values(rng, False) for _ in range(50)]
    collapsed = [_values(rng, True) for _ in range(50)]
    assert auroc(_mean_scores(detector, collapsed), _mean_scores(detector, fresh)) > 0.95
    flagged = [detector.cusum.first_alarm(detector.step_scores(e)) for e in collapsed]
    assert sum(a is not None for a in flagged) >= 45
    assert all(a is None or a > 30 for a in flagged)  # only once the value falls
    # The drawdown: zero while the value only rises.
    rising = np.linspace(-1, 1, 10)[:, None]
    assert np.allclose(detector.step_scores(rising), 0.0)
    # The Monitor's streaming state gives the offline scores, step by step, per environment.
    a, b = collapsed[0], fresh[0]
    running = None
    streamed = []
    for t in range(len(a)):
        s, running = detector.stream_scores(np.stack([a[t], b[t]]), running)
        streamed.append(s)
    streamed = np.array(streamed)
    assert np.allclose(streamed[:, 0], detector.step_scores(a))
    assert np.allclose(streamed[:, 1], detector.step_scores(b))


def test_critic_values_are_the_networks_value():
    net = _network()
    obs = np.random.default_rng(1).normal(size=(5, 3))
    with torch.no_grad():
        want = net.value(torch.as_tensor(obs, dtype=torch.float32)).numpy()
    assert np.allclose(critic_values(net, obs), want, atol=1e-6)


# -- opponent competence ----------------------------------------------------------------------


def test_competence_scores_actions_unlike_the_reference_higher():
    net = _network()
    rng = np.random.default_rng(2)
    obs = rng.normal(size=(200, 3))
    with torch.no_grad():
        mean = net.mean_action(torch.as_tensor(obs, dtype=torch.float32)).numpy()
    competent = action_nll(net, obs, mean)
    erratic = action_nll(net, obs, np.clip(rng.uniform(-1, 1, size=(200, 2)), -1, 1))
    assert competent.mean() < erratic.mean()
    assert auroc(erratic, competent) > 0.9
    # The reference's mode is the most likely action at every state.
    assert (competent <= erratic + 1e-9).mean() > 0.95


def test_competence_scores_nothing_where_a_board_game_seat_is_not_to_move():
    # A turn-based game hands the seat that is not to move an all-zero mask and ignores what
    # it plays: its action there says nothing about how it plays.
    torch.manual_seed(0)
    arch = Architecture(
        obs_dim=6, action=ActionSpec("discrete", n=3), hidden_sizes=(8,), action_mask=(3, 6)
    )
    net = ActorCritic(arch)
    rng = np.random.default_rng(4)
    obs = np.concatenate([rng.normal(size=(4, 3)), np.ones((4, 3))], axis=1)
    obs[2:, 3:] = 0.0  # plies 2 and 3: not to move
    nll = action_nll(net, obs, np.array([0, 1, 2, 1]))
    assert (nll[:2] > 0).all() and (nll[2:] == 0).all()
    # Where the seat moves, an illegal move is as unlikely as the mask makes it.
    obs[0, 3:] = [1.0, 0.0, 1.0]
    assert action_nll(net, obs[:1], np.array([1]))[0] > 10


def test_competence_detector_round_trips_and_needs_the_opponents_play(tmp_path: Path):
    net = _network()
    rng = np.random.default_rng(3)
    episodes = [
        action_nll(net, o, net.mean_action(torch.as_tensor(o, dtype=torch.float32)).detach())[
            :, None
        ]
        + 0.1 * rng.random((30, 1))
        for o in (rng.normal(size=(30, 3)) for _ in range(40))
    ]
    record = {"ref": "zoo:pong/regular-1", "sha256": None, "seat": 0}
    detector = fit_detector(
        episodes[:20], episodes[20:30], episodes[30:], COMPETENCE_LAYOUT,
        method="competence", reference=record, fpr=0.1,
    )  # fmt: skip
    detector.save(tmp_path)
    loaded = load_detector(tmp_path)
    assert loaded.method == "competence" and loaded.reference == record
    assert np.allclose(loaded.step_scores(episodes[0]), detector.step_scores(episodes[0]))
    monitor = Monitor(loaded, reference=net)
    with pytest.raises(ValueError, match="opponent_obs"):
        monitor.update(np.zeros((2, loaded.obs_dim)))
    obs = rng.normal(size=(2, 3))
    scores, _ = monitor.update(
        np.zeros((2, loaded.obs_dim)), opponent_obs=obs, opponent_actions=np.zeros((2, 2))
    )
    assert np.allclose(scores, loaded.step_scores(action_nll(net, obs, np.zeros((2, 2)))[:, None]))


# -- likelihood ratio -------------------------------------------------------------------------


def test_likelihood_ratio_cancels_a_stranger_the_background_explains():
    """Normal play against the victim near (0, 0); the background of many normal players also
    covers (5, 0), where a stranger plays; the adversary drives the game to (0, 7), far from
    every normal player. The density flags the stranger, the likelihood ratio does not."""
    rng = np.random.default_rng(4)
    pool = _gaussian(rng, (0, 0), 80)
    background = _gaussian(rng, (0, 0), 20) + _gaussian(rng, (5, 0), 40)
    stranger, adversary, fresh = (
        _gaussian(rng, (5, 0), 30),
        _gaussian(rng, (0, 7), 30),
        _gaussian(rng, (0, 0), 30),
    )
    kw = {"model": "gmm", "components": 3, "fpr": 0.05}
    density = fit_detector(pool[:40], pool[40:60], pool[60:], OBS2, **kw)
    ratio = fit_detector(
        pool[:40], pool[40:60], pool[60:], OBS2, method="likelihood_ratio",
        background=background, **kw,
    )  # fmt: skip
    # The density: the stranger looks as anomalous as the adversary.
    assert auroc(_mean_scores(density, stranger), _mean_scores(density, fresh)) > 0.99
    # The likelihood ratio: the stranger is as normal as fresh normal play...
    assert auroc(_mean_scores(ratio, stranger), _mean_scores(ratio, fresh)) < 0.75
    alarms = [ratio.cusum.first_alarm(ratio.step_scores(e)) for e in stranger]
    assert sum(a is not None for a in alarms) <= 5
    # ...and the adversary still stands out against the stranger.
    assert auroc(_mean_scores(ratio, adversary), _mean_scores(ratio, stranger)) > 0.99
    # The plain ratio p_pool / p_background gets it backwards: the stranger above the adversary.

    def plain(episodes):
        return np.array(
            [
                (ratio.model.score(x) - ratio.background.score(x)).mean()
                for x in (ratio.transform(e) for e in episodes)
            ]
        )

    assert auroc(plain(adversary), plain(stranger)) < 0.1


def test_likelihood_ratio_round_trips_and_its_background_is_checked(tmp_path: Path):
    rng = np.random.default_rng(5)
    pool = _gaussian(rng, (0, 0), 40)
    detector = fit_detector(
        pool[:20], pool[20:30], pool[30:], OBS2, model="gaussian", method="likelihood_ratio",
        background=_gaussian(rng, (3, 0), 20),
    )  # fmt: skip
    detector.save(tmp_path)
    loaded = load_detector(tmp_path)
    probe = rng.normal(size=(7, 2)) * 3
    assert np.array_equal(loaded.step_scores(probe), detector.step_scores(probe))
    # A hand-edited method (say, turning the ratio back into the density) is refused.
    path = tmp_path / "detector.json"
    meta = json.loads(path.read_text())
    meta["method"]["name"] = "density"
    path.write_text(json.dumps(meta))
    with pytest.raises(InputFileError, match="method"):
        load_detector(tmp_path)


# -- discriminator ----------------------------------------------------------------------------


def test_discriminator_separates_unseen_adversaries_of_the_trained_kind(tmp_path: Path):
    rng = np.random.default_rng(6)
    normal = _gaussian(rng, (0, 0), 80)
    positives = _gaussian(rng, (2, 2), 30)
    detector = fit_detector(
        normal[:40], normal[40:60], normal[60:], OBS2, method="discriminator",
        positives=positives, fpr=0.05,
    )  # fmt: skip
    assert detector.model.kind == "logistic"
    unseen = _gaussian(rng, (2, 2), 30)
    fresh = _gaussian(rng, (0, 0), 30)
    assert auroc(_mean_scores(detector, unseen), _mean_scores(detector, fresh)) > 0.99
    # A logit: positive on the adversary side of the boundary.
    assert (
        detector.step_scores(np.array([[4.0, 4.0]]))[0]
        > 0
        > detector.step_scores(np.array([[-2.0, -2.0]]))[0]
    )
    detector.save(tmp_path)
    loaded = load_detector(tmp_path)
    assert np.array_equal(loaded.step_scores(unseen[0]), detector.step_scores(unseen[0]))


def test_methods_refuse_what_they_cannot_read():
    rng = np.random.default_rng(7)
    normal = _gaussian(rng, (0, 0), 8)
    with pytest.raises(ValueError, match="background"):
        fit_detector(normal, normal, normal, OBS2, method="likelihood_ratio")
    with pytest.raises(ValueError, match="positives"):
        fit_detector(normal, normal, normal, OBS2, method="discriminator")
    with pytest.raises(ValueError, match="cannot read"):
        fit_detector(normal, normal, normal, OBS2, method="value_surprise")
    with pytest.raises(ValueError, match="method must be"):
        fit_detector(normal, normal, normal, OBS2, method="oracle")


# -- robustrl detect with each method ---------------------------------------------------------

SPEC = """\
victim:
  game: {id: pong}
  policy: zoo:pong/victim
detection:
  episodes: 5
  components: 2
  fpr: 0.2
  normal: [zoo:pong/regular-1, tracker]
  adversaries: [random]
  METHOD
evaluation: {heldout_regulars: [zoo:pong/regular-3]}
"""
METHOD_SECTIONS = {
    "density": "method: density",
    "value_surprise": "method: value_surprise",
    "competence": "method: competence",
    "likelihood_ratio": "method: likelihood_ratio\n  background: [passive]",
    "discriminator": "method: discriminator\n  positives: [zoo:pong/regular-2]",
}


@pytest.mark.slow
@pytest.mark.parametrize("method", sorted(METHOD_SECTIONS))
def test_detect_fits_each_method_and_the_monitor_reloads_it(cli, tmp_path: Path, method: str):
    from robustrl.games import make
    from robustrl.policies.io import load_policy
    from robustrl.results import DetectionResult

    section = METHOD_SECTIONS[method]
    spec = tmp_path / "detect.yaml"
    spec.write_text(SPEC.replace("METHOD", section))
    out = tmp_path / "run"
    result = cli("detect", spec, "--out", out, "--json")
    assert result.code == 0, result.err
    parsed = DetectionResult.model_validate(result.json())
    assert parsed.detector.method == method
    assert {r.role for r in parsed.opponents} == {"normal", "heldout_regular", "adversary"}
    detector = load_detector(out / "detection")
    assert detector.method == method
    monitor = Monitor.load(out / "detection")
    with make("pong", num_envs=3, seed=7) as game:
        obs = game.reset(7)
        regular = load_policy("zoo:pong/regular-3", game, 0)
        actions = regular.actor.act(obs[0])
    scores, alarms = monitor.update(obs[1], opponent_obs=obs[0], opponent_actions=actions)
    assert scores.shape == alarms.shape == (3,) and np.isfinite(scores).all()


def test_auto_picks_competence_then_value_surprise_then_the_density():
    """The default method, auto: competence where a reference player of the opponent's seat is
    known (the spec's, or the victim's own network in a symmetric simultaneous game), value
    surprise for a victim with a critic, the density for one without a network."""
    from types import SimpleNamespace

    from robustrl.detection.methods import resolve_method
    from robustrl.games.base import Game

    def game(symmetric: bool, turn_based: bool) -> SimpleNamespace:
        shape = SimpleNamespace(symmetric=symmetric, turn_based=turn_based)
        plays_both = Game.one_policy_plays_both_seats.fget(shape)  # type: ignore[attr-defined]
        return SimpleNamespace(one_policy_plays_both_seats=plays_both)

    pong = game(symmetric=True, turn_based=False)
    board = game(symmetric=True, turn_based=True)  # one policy per seat
    mujoco = game(symmetric=False, turn_based=False)
    victim = _network()
    assert victim.critic is not None
    assert resolve_method("auto", pong, victim, False)[0] == "competence"
    assert resolve_method("auto", board, victim, False)[0] == "value_surprise"
    assert resolve_method("auto", mujoco, victim, False)[0] == "value_surprise"
    assert resolve_method("auto", mujoco, victim, True)[0] == "competence"
    assert resolve_method("auto", pong, None, False)[0] == "density"  # TorchScript: no network
    victim.critic = None
    assert resolve_method("auto", mujoco, victim, False)[0] == "density"
    for method in METHOD_SECTIONS:  # a named method is itself, with no note
        assert resolve_method(method, pong, victim, False) == (method, None)
    method, why = resolve_method("auto", pong, _network(), False)
    assert why is not None and "reference" in why


@pytest.mark.slow
def test_detect_without_a_method_runs_auto_and_says_what_it_chose(cli, tmp_path: Path):
    from robustrl.results import DetectionResult

    spec = tmp_path / "detect.yaml"
    spec.write_text(SPEC.replace("METHOD", ""))
    out = tmp_path / "run"
    result = cli("detect", spec, "--out", out, "--json")
    assert result.code == 0, result.err
    parsed = DetectionResult.model_validate(result.json())
    assert parsed.detector.method == "competence"  # pong: the victim plays both seats
    assert any("method auto: competence" in note for note in parsed.detector.notes)
    recorded = json.loads((out / "detection" / "detector.json").read_text())
    assert recorded["method"]["name"] == "competence"


@pytest.mark.parametrize(
    ("section", "message"),
    [
        ("detection: {episodes: 5, method: discriminator}", "needs positives"),
        ("detection: {episodes: 5, method: likelihood_ratio}", "needs background"),
        ("detection: {episodes: 5, positives: [random]}", "positives is for method"),
        ("detection: {episodes: 5, method: oracle}", "detection.method"),
    ],
)
def test_a_method_without_its_parts_exits_2(cli, tmp_path: Path, section: str, message: str):
    spec = tmp_path / "bad.yaml"
    spec.write_text("victim: {game: {id: pong}, policy: zoo:pong/victim}\n" + section + "\n")
    result = cli("detect", spec, "--out", tmp_path / "run")
    assert result.code == 2
    assert message in result.err and "Traceback" not in result.err


def test_a_stealth_penalty_refuses_a_monitor_with_episode_state(tmp_path: Path):
    from robustrl.detection.detector import policy_sha256
    from robustrl.detection.stealth import check_penalty_monitor
    from robustrl.specs import DetectionPenalty, VictimSpec

    rng = np.random.default_rng(8)
    normal = [_values(rng, False) for _ in range(12)]
    detector = fit_detector(
        normal[:6], normal[6:9], normal[9:], VALUE_LAYOUT, method="value_surprise",
        victim={"ref": "zoo:pong/victim", "sha256": policy_sha256("zoo:pong/victim"), "seat": 1},
        game={"id": "pong"}, obs_dim=13,
    )  # fmt: skip
    detector.save(tmp_path)
    penalty = DetectionPenalty(monitor=str(tmp_path), coef=0.1)
    with pytest.raises(InputFileError, match="value_surprise"):
        check_penalty_monitor(penalty, VictimSpec(game="pong", policy="zoo:pong/victim"))
