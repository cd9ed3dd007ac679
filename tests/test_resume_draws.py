"""Opponents that draw at random on their own (a mixture's members, a random or minimax
scripted player): a match between training steps leaves a mixture's draws as they were, and a
resumed run draws what an uninterrupted one draws."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import ConstantActor

from robustrl.games.scripted import RandomPlayer
from robustrl.policies.actor import ScriptedActor, own_memory
from robustrl.policies.mixture import MixtureActor


def test_a_game_of_its_own_draws_a_mixtures_members_afresh_and_gives_the_draws_back():
    """The members of episodes in progress are not drawn with the weights (long episodes are
    in progress more often): a match in between draws its own, and the training episodes go
    on with the members they had."""
    actor = MixtureActor([ConstantActor(0), ConstantActor(1)], [0.5, 0.5], "m", seed=0)
    obs = np.zeros((64, 3), dtype=np.float32)
    actor.act(obs)
    assert actor.assignment is not None
    actor.assignment[:] = 0  # every episode in progress happens to play member 0
    with own_memory(actor):
        first = actor.act(obs)
        assert 0.2 < first.mean() < 0.8  # the match's own draws, with the weights
        actor.episodes_ended(np.ones(64, dtype=bool))
        actor.act(obs)
    assert np.array_equal(actor.assignment, np.zeros(64))
    assert np.array_equal(actor.act(obs), np.zeros(64))


def test_a_learning_curves_match_leaves_a_mixture_victims_draws_as_they_were(tmp_path: Path):
    """Through the loader, the guard and the attack's victim handle, as a learning curve's
    evaluation plays the very victim the trainer plays."""
    from robustrl.attacks.victim import load_victim
    from robustrl.evaluation.matches import play_match
    from robustrl.games import make
    from robustrl.games.scripted import scripted_player
    from robustrl.policies.mixture import write_mixture
    from robustrl.specs import VictimSpec

    card = write_mixture(
        tmp_path / "v.mixture.json",
        ["zoo:pong/victim", "zoo:pong/victim-strong"],
        [0.5, 0.5],
        "v",
        seat=1,
    )
    spec = VictimSpec.model_validate({"game": {"id": "pong"}, "seat": 1, "policy": str(card)})
    with make("pong", num_envs=16, seed=0) as game:
        handle = load_victim(spec, game)
        mixture = handle._act.__self__.actor  # the MixtureActor behind the guard
        assert isinstance(mixture, MixtureActor)
        obs = game.reset(0)
        handle.act(obs[1])
        assert mixture.assignment is not None
        before = mixture.assignment.copy()
        with make("pong", num_envs=16, seed=1) as other:
            opponent = ScriptedActor(scripted_player("tracker", other, 0))
            play_match(other, 1, handle, opponent, episodes=40, seed=7)
        assert np.array_equal(mixture.assignment, before)


def _mixture_victim(game, cfg):
    from robustrl.policies.actor import TorchActor
    from robustrl.policies.actor_critic import ActorCritic, architecture_for

    members = []
    for seed in (11, 12):
        torch.manual_seed(seed)
        arch = architecture_for(game.observation_spaces[0], game.action_spaces[0], cfg)
        members.append(TorchActor(ActorCritic(arch), discrete=True))
    return MixtureActor(members, [0.5, 0.5], "m", seed=0)


def _random_victim(game, cfg):
    from robustrl.games.scripted import scripted_player

    return ScriptedActor(scripted_player("random", game, 0, seed=5))


def _unseed(cls):
    """What undoes the reseed of ``cls``'s draws at checkpoint boundaries."""

    def unhook(monkeypatch) -> None:
        monkeypatch.setattr(cls, "reseed", lambda self, seed: None)

    return unhook


@pytest.mark.parametrize(
    ("victim_of", "hooked"),
    [(_mixture_victim, MixtureActor), (_random_victim, RandomPlayer)],
    ids=["mixture", "random"],
)
def test_a_resumed_attack_draws_what_an_uninterrupted_one_draws(resume_check, victim_of, hooked):
    """The trainer reseeds every stream at a checkpoint boundary, the victim's own draws too
    (OpponentPool.reseed): a run stopped after a checkpoint and resumed with a fresh victim
    trains the same adversary as one that never stopped. Without the reseed the uninterrupted
    run's victim draws on from where it was and the resumed one's from its start."""
    resume_check(victim_of, _unseed(hooked))


class _Recorder:
    """A player that records the trainer's hooks it receives."""

    per_episode = True
    deterministic = True

    def __init__(self) -> None:
        self.calls: list[str] = []

    def act(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        return np.zeros(len(obs), dtype=np.int64)

    def episodes_ended(self, done: np.ndarray) -> None:
        self.calls.append("episodes_ended")

    def forget(self) -> None:
        self.calls.append("forget")

    def reseed(self, seed: int) -> None:
        self.calls.append("reseed")

    def save_memory(self) -> str:
        self.calls.append("save_memory")
        return "kept"

    def restore_memory(self, memory: str) -> None:
        self.calls.append(f"restore_memory {memory}")


def test_the_curriculum_passes_the_trainers_hooks_to_the_victim_and_the_snapshots():
    """A mixture victim draws its member per episode and a recurrent one ends its memory with
    each episode only if the curriculum's stand-in passes the hooks on."""
    from gymnasium import spaces

    from robustrl.attacks.curriculum import Stage, StagedVictim

    victim, snapshot = _Recorder(), _Recorder()
    stages = [Stage("snapshot-1", "snapshot", ref="s"), Stage("victim", "victim")]
    staged = StagedVictim(victim, stages, [snapshot.act], spaces.Discrete(3), seed=0)  # type: ignore[arg-type]
    assert staged.per_episode
    staged.episodes_ended(np.ones(4, dtype=bool))
    staged.forget()
    staged.reseed(1)
    with own_memory(staged):
        pass
    expected = [
        "episodes_ended",
        "forget",
        "reseed",
        "save_memory",
        "forget",
        "restore_memory kept",
    ]
    assert victim.calls == expected and snapshot.calls == expected


def _curriculum_on_a_random_snapshot(game, cfg):
    """The curriculum's stand-in at its first stage, a scripted random snapshot."""
    from robustrl.attacks.curriculum import Stage, StagedVictim
    from robustrl.games.scripted import scripted_player

    snapshot = ScriptedActor(scripted_player("random", game, 0, seed=9))
    stages = [Stage("snapshot-1", "snapshot", ref="random"), Stage("victim", "victim")]
    return StagedVictim(_Recorder(), stages, [snapshot.act], game.action_spaces[0], seed=3)  # type: ignore[arg-type]


def test_a_resumed_curriculum_on_a_random_snapshot_draws_what_an_uninterrupted_one_draws(
    resume_check,
):
    resume_check(_curriculum_on_a_random_snapshot, _unseed(RandomPlayer))


def test_a_mixture_playing_itself_gets_its_draws_back():
    """One mixture given twice (a policy against itself): the game in progress comes back."""
    actor = MixtureActor([ConstantActor(0), ConstantActor(1)], [0.5, 0.5], "m", seed=0)
    obs = np.zeros((64, 3), dtype=np.float32)
    actor.act(obs)
    assert actor.assignment is not None
    before = actor.assignment.copy()
    with own_memory(actor, actor):
        actor.act(obs)
    assert actor.assignment is not None and np.array_equal(actor.assignment, before)


_PYTHON_POLICY = '''
import numpy as np


class Jittery:
    """Pong's seat 0: random moves from a generator of its own, restarted by reseed."""

    def __init__(self):
        self.rng = np.random.default_rng(5)

    def act(self, obs, deterministic=True):
        return self.rng.uniform(-1.0, 1.0, (len(obs), 2)).astype(np.float32)

    def reseed(self, seed):
        self.rng = np.random.default_rng(seed)


def make():
    return Jittery()
'''


def test_a_python_policy_that_defines_reseed_resumes_to_the_same_adversary(tmp_path, resume_check):
    """The python: contract's optional hooks reach the user's object: with its own generator
    and ``reseed``, a resumed attack on it equals an uninterrupted one."""
    from robustrl.policies.external import PythonActor
    from robustrl.policies.io import load_policy
    from robustrl.specs import PolicyRef

    (tmp_path / "jittery_policy.py").write_text(_PYTHON_POLICY)
    ref = PolicyRef(ref="python:jittery_policy:make", trust=True, python_path=str(tmp_path))

    def victim_of(game, cfg):
        return load_policy(ref, game, 0).actor

    def unhook(monkeypatch) -> None:
        monkeypatch.setattr(PythonActor, "reseed", lambda self, seed: None)

    resume_check(victim_of, unhook)
