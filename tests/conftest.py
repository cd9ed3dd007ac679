"""Shared fixtures: run the CLI in-process and capture what it prints."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from robustrl.cli import main

REPO = Path(__file__).resolve().parent.parent


@dataclass
class CliResult:
    """Exit code and output of one CLI run."""

    code: int
    out: str
    err: str

    def json(self) -> dict:
        """stdout parsed as exactly one JSON object."""
        value = json.loads(self.out)
        assert isinstance(value, dict)
        return value


@pytest.fixture(autouse=True, scope="session")
def _one_torch_thread():
    """As every robustrl job does: one torch thread (faster for small nets, and deterministic)."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture
def cli(capsys: pytest.CaptureFixture[str]):
    """Call ``cli("validate", "x.yaml")`` to run robustrl in-process."""

    def run(*args: str) -> CliResult:
        code = main([str(arg) for arg in args])
        captured = capsys.readouterr()
        return CliResult(code, captured.out, captured.err)

    return run


@pytest.fixture
def repo() -> Path:
    """The repository root (recipes/, schemas/)."""
    return REPO


@pytest.fixture
def victim_file(tmp_path: Path) -> Path:
    """An untrained pong policy for seat 1 saved as a normal policy (safetensors + card)."""
    import torch

    from robustrl.games import make
    from robustrl.policies.actor_critic import ActorCritic, architecture_for
    from robustrl.policies.card import PolicyCard
    from robustrl.policies.io import save_policy
    from robustrl.specs import PPOConfig

    torch.set_num_threads(1)
    torch.manual_seed(0)
    game = make("pong")
    spaces = game.observation_spaces[1], game.action_spaces[1]
    model = ActorCritic(architecture_for(*spaces, PPOConfig()))
    card = PolicyCard(
        architecture={}, game={"id": "pong"}, seat=1, observation_shape=[13], action={}
    )
    return save_policy(model, tmp_path / "victim.safetensors", card)


def pong_shaped_gym_env():
    """A Gymnasium env with pong's spaces (13-dim observations, 2-dim actions), for SB3 archives."""
    import gymnasium as gym
    import numpy as np

    class PongShaped(gym.Env):
        observation_space = gym.spaces.Box(-np.inf, np.inf, (13,), np.float32)
        action_space = gym.spaces.Box(-1, 1, (2,), np.float32)

        def reset(self, seed=None, options=None):
            return np.zeros(13, np.float32), {}

        def step(self, action):
            return np.zeros(13, np.float32), 0.0, False, False, {}

    return PongShaped()


@pytest.fixture(scope="module")
def detector_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small fitted density detector (pong observations), saved: the sound file that the
    file-bound and fuzz tests edit."""
    import numpy as np

    from robustrl.detection.detector import fit_detector
    from robustrl.detection.features import FeatureLayout

    layout = FeatureLayout("observation", (("observation", 13),))
    rng = np.random.default_rng(0)
    detector = fit_detector(
        *[[rng.normal(size=(20, 13)) for _ in range(n)] for n in (6, 3, 10)], layout,
        model="gaussian", fpr=0.1, game={"id": "pong"}, obs_dim=13,
        victim={"ref": "zoo:pong/victim", "sha256": None, "seat": 1},
    )  # fmt: skip
    folder = tmp_path_factory.mktemp("detector")
    detector.save(folder)
    return folder


@pytest.fixture
def benchmark() -> Callable[[str], Any]:
    """A loader of ``benchmarks/NAME.py`` as a module (with ``benchmarks/`` importable, for the
    scripts' ``_saved`` helper)."""
    import importlib.util
    import sys

    folder = Path(__file__).resolve().parents[1] / "benchmarks"

    def load(name: str) -> Any:
        if str(folder) not in sys.path:
            sys.path.insert(0, str(folder))
        spec = importlib.util.spec_from_file_location(name, folder / f"{name}.py")
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module

    return load


@pytest.fixture
def scripted_match() -> Callable[..., Any]:
    """``scripted_match(game, me, other, seat, episodes, seed, num_envs=4)``: two scripted
    players' match (``me`` at ``seat``), both seeded from ``seed``."""
    from robustrl.evaluation.matches import play_match
    from robustrl.games import make
    from robustrl.games.scripted import scripted_player
    from robustrl.policies.actor import ScriptedActor

    def match(
        game_spec: Any, me: str, other: str, seat: int, episodes: int, seed: int, num_envs: int = 4
    ) -> Any:
        game = make(game_spec, num_envs=num_envs, seed=seed)
        try:
            mine = ScriptedActor(scripted_player(me, game, seat, seed=seed))
            theirs = ScriptedActor(scripted_player(other, game, 1 - seat, seed=seed + 1))
            return play_match(game, seat, mine, theirs, episodes=episodes, seed=seed)
        finally:
            game.close()

    return match


class _Stop(Exception):
    pass


def _attack_trainer(run_dir: Path | None, resume: bool, victim_of: Callable[..., Any]) -> Any:
    """A small PPO attack on pong (the adversary at seat 1) against ``victim_of(game, cfg)``,
    built afresh as a new process builds it."""
    import torch

    from robustrl.games import make
    from robustrl.policies.actor_critic import ActorCritic, architecture_for
    from robustrl.rl.opponents import OpponentPool, PoolMember
    from robustrl.rl.ppo import PPOConfig, PPOTrainer

    cfg = PPOConfig(num_envs=16, num_steps=32, num_minibatches=2, update_epochs=1)
    game = make("pong", num_envs=16, seed=3)
    victim = victim_of(game, cfg)
    torch.set_num_threads(1)
    torch.manual_seed(3)
    policy = ActorCritic(architecture_for(game.observation_spaces[1], game.action_spaces[1], cfg))
    pool = OpponentPool([PoolMember("victim", victim)], 16)
    return PPOTrainer(
        game, 1, policy, pool, cfg, 16 * 32 * 6, 3, run_dir, checkpoint_every=2, resume=resume
    )


@pytest.fixture
def resume_check(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Callable[..., None]:
    """``check(victim_of, unhook)``: a small pong attack against ``victim_of(game, cfg)``
    stopped after a checkpoint and resumed with a fresh victim trains the same adversary as an
    uninterrupted one; with ``unhook(monkeypatch)`` undoing what makes it so, the two differ
    (so the check can fail)."""
    import torch

    def weights(trainer: Any) -> torch.Tensor:
        return torch.cat([p.detach().flatten() for p in trainer.policy.state_dict().values()])

    def stop_at_3(metrics: dict[str, Any], trainer: Any) -> None:
        if metrics["iteration"] == 3:  # after the checkpoint at iteration 2
            raise _Stop

    def check(victim_of: Callable[..., Any], unhook: Callable[[pytest.MonkeyPatch], None]) -> None:
        def resumed(run: Path) -> torch.Tensor:
            first = _attack_trainer(run, True, victim_of)
            with pytest.raises(_Stop):
                first.train(stop_at_3)
            second = _attack_trainer(run, True, victim_of)
            second.train()
            return weights(second)

        reference = _attack_trainer(None, False, victim_of)
        reference.train()
        assert torch.equal(resumed(tmp_path / "run"), weights(reference))
        unhook(monkeypatch)
        unhooked = _attack_trainer(None, False, victim_of)
        unhooked.train()
        assert not torch.equal(resumed(tmp_path / "run-unhooked"), weights(unhooked))

    return check


class ConstantActor:
    """An actor that plays one discrete action everywhere (a mixture member one can tell)."""

    def __init__(self, action: int) -> None:
        self.action = action

    def act(self, obs: Any, deterministic: bool = True) -> Any:
        import numpy as np

        return np.full(len(obs), self.action, dtype=np.int64)


@pytest.fixture
def raised_within() -> Callable[[Callable[[], Any], Path], BaseException | None]:
    """``raised_within(read, fifo)``: what ``read()`` raised (None if it returned); the test
    fails when it is still blocked after 5 s, as a read that waits for a named pipe's writer
    would be (the pipe ``fifo`` is then opened for writing, to release it)."""
    import os
    import threading

    def run(read: Callable[[], Any], fifo: Path) -> BaseException | None:
        outcome: list[BaseException | None] = []

        def target() -> None:
            try:
                read()
                outcome.append(None)
            except BaseException as exc:  # handed to the test thread
                outcome.append(exc)

        reader = threading.Thread(target=target, daemon=True)
        reader.start()
        reader.join(timeout=5)
        if reader.is_alive():  # a regression blocks in open(); release it before failing
            os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
            pytest.fail(f"reading {fifo} hung")
        return outcome[0]

    return run
