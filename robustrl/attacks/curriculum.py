"""``curriculum``: victim-play with a curriculum of weaker victims (Wang et al. 2023, ICML).

Wang et al. ("Adversarial Policies Beat Superhuman Go AIs") train the adversary against the
frozen victim, but not against the full-strength victim from the start: it first plays weaker
versions of it (earlier checkpoints, less search), and moves on to the next one once its win
rate over the most recent games against the current one passes a threshold. Their curriculum
(``go_attack``'s ``curriculum.py``) measures the rate over a rolling window of the last games
against the current victim only, waits until the window is full, counts a tie as not a win, and
stays at the last victim once it gets there. robustrl does the same, with these stages:

1. each of ``snapshots`` (weakest first), loaded like the victim at the victim's seat;
2. the victim itself with each of ``noise_levels`` (noisiest first): for a Box action,
   ``a_v + N(0, (level * (high - low) / 2)^2)`` per component, clipped to the bounds as the
   game clips; for a Discrete one, with probability ``level`` an action drawn uniformly from
   all of them (the victim's own included), or from the legal ones where the game has an
   action mask;
3. the real victim, where the curriculum stays.

Where the paper leaves a choice, robustrl's:

- The window is counted in episodes from the trainer's per-iteration statistics
  (:class:`~robustrl.rl.ppo.EpisodeStats`): the last ``window`` finished episodes of the stage
  are the newest iterations' episodes, the oldest of them pro-rated when only part of it fits.
- A stage also ends once it has used ``max_stage_fraction`` of the training budget (reason
  ``budget``; by default an equal share, 1 / (weaker stages + 1)), so the adversary always
  trains against the real victim; the spec refuses a fraction that, times the weaker stages,
  could use the whole budget. Go_attack has no such limit (its runs were stopped by hand).
- The advance takes effect at the next rollout, so episodes in progress finish against the new
  stage and count for it.
- The threshold is reached at ``>=`` (go_attack moves on at ``>``).

The stand-in (:class:`StagedVictim`) is what the adversary trains against; the learning curve
and the final evaluation play the real victim. Like the victim's handle
(:class:`~robustrl.attacks.victim.VictimHandle`) it only acts: the victim and the snapshots
are called, never read. Stage changes
are logged per iteration (``curriculum/stage``, ``curriculum/stage_win_rate``,
``curriculum/stage_episodes``) and each one as ``curriculum/entered/<stage>/<reason>`` = the
timestep it happened, carried in every later iteration's metrics, so the last iteration's
metrics (a seed's ``metrics`` in its result) hold the whole history. The checkpoint holds the
stage, its counters, the history and the noise generator's state, so a resumed run plays the
same noise as an uninterrupted one (a scripted ``random`` snapshot or a mixture draws from a
generator of its own, seeded from the training seed and reseeded where the trainer resets the
game). The stand-in passes the trainer's hooks on to the victim and the snapshots, so a mixture
draws its member per episode and a recurrent policy's memory ends with each episode.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from gymnasium import spaces

from robustrl.attacks.registry import Attack, register
from robustrl.attacks.victim import Target, VictimHandle
from robustrl.errors import PolicyLoadError, SpecError
from robustrl.games.base import Game, action_mask_slice
from robustrl.games.scripted import legal_moves, uniform_legal
from robustrl.policies.actor import ForwardsHooks, reseed_each
from robustrl.policies.io import load_policy
from robustrl.rl.ppo import Extension, PPOTrainer
from robustrl.specs import CurriculumAttackSpec

#: The noise generator's stream next to the training seed (and of scripted snapshots' seeds).
NOISE_STREAM = 0x63757272

StageKind = Literal["snapshot", "noise", "victim"]


@dataclass(frozen=True)
class Stage:
    """One stage of the curriculum: whom the adversary plays while it lasts."""

    name: str
    """``snapshot-K`` (1-based, in the spec's order), ``noise-LEVEL`` or ``victim``."""
    kind: StageKind
    ref: str | None = None
    """The snapshot's policy reference (snapshots only)."""
    level: float = 0.0
    """The noise level (noise stages only)."""


def curriculum_stages(spec: CurriculumAttackSpec) -> list[Stage]:
    """The stages of ``spec`` in order: snapshots, noise levels, then the real victim."""
    stages = [
        Stage(f"snapshot-{i + 1}", "snapshot", ref=ref.ref) for i, ref in enumerate(spec.snapshots)
    ]
    stages += [Stage(f"noise-{level:g}", "noise", level=level) for level in spec.noise_levels]
    stages.append(Stage("victim", "victim"))
    return stages


class StagedVictim(ForwardsHooks):
    """The victim's seat as the curriculum plays it: the current stage acts for all N envs.

    Black-box like :class:`~robustrl.attacks.victim.VictimHandle`: it holds the victim's handle
    and the snapshots' ``act`` functions, and only calls them.

    :param victim: the real victim.
    :param stages: the stages, the real victim last (:func:`curriculum_stages`).
    :param snapshot_acts: the snapshots' ``act(obs, deterministic=...)``, one per snapshot stage,
        in the stages' order.
    :param space: the victim seat's action space (Box with finite bounds, or Discrete).
    :param seed: the training seed; the noise generator is seeded from it.
    """

    def __init__(
        self,
        victim: VictimHandle,
        stages: Sequence[Stage],
        snapshot_acts: Sequence[Callable[..., np.ndarray]],
        space: spaces.Space,
        seed: int,
        mask_slice: slice | None = None,
    ) -> None:
        if not stages or stages[-1].kind != "victim":
            raise ValueError("a curriculum ends at the real victim")
        if sum(s.kind == "snapshot" for s in stages) != len(snapshot_acts):
            raise ValueError("one act function per snapshot stage")
        self._victim = victim
        self.stages = tuple(stages)
        acts = iter(snapshot_acts)
        self._acts = [next(acts) if s.kind == "snapshot" else None for s in self.stages]
        self._space = space
        #: The victim's legal-move mask in its observation (turn-based games): noise then
        #: replaces a move with a uniform legal one.
        self._mask_slice = mask_slice
        if isinstance(space, spaces.Box):
            self._low = np.asarray(space.low)
            self._high = np.asarray(space.high)
            self._half_range = (self._high - self._low) / 2.0
        self._rng = np.random.default_rng(np.random.SeedSequence([seed, NOISE_STREAM]))
        self.index = 0

    @property
    def stage(self) -> Stage:
        """The stage being played."""
        return self.stages[self.index]

    @property
    def final(self) -> bool:
        """True at the real victim, the last stage."""
        return self.index == len(self.stages) - 1

    def advance(self) -> Stage:
        """Move to the next stage (the real victim stays); returns the stage now played."""
        self.index = min(self.index + 1, len(self.stages) - 1)
        return self.stage

    def act(self, obs: np.ndarray, deterministic: bool | None = None) -> np.ndarray:
        """The current stage's actions for a batch of observations (N, ...).

        Snapshots and the victim play as the victim's spec says (its ``deterministic``),
        whatever is asked, as :meth:`VictimHandle.act` does.
        """
        stage = self.stage
        if stage.kind == "snapshot":
            act = self._acts[self.index]
            assert act is not None
            return act(obs, deterministic=self._victim.deterministic)
        actions = self._victim.act(obs)
        if stage.kind == "victim":
            return actions
        return self._noisy(np.asarray(actions), stage.level, obs)

    def _noisy(self, actions: np.ndarray, level: float, obs: np.ndarray) -> np.ndarray:
        space = self._space
        if isinstance(space, spaces.Box):
            noise = self._rng.standard_normal(actions.shape) * (level * self._half_range)
            noisy = np.minimum(np.maximum(actions + noise, self._low), self._high)
            return noisy.astype(space.dtype, copy=False)
        assert isinstance(space, spaces.Discrete)
        n = len(actions)
        replace = self._rng.random(n) < level
        if self._mask_slice is not None:
            uniform = uniform_legal(self._rng, legal_moves(obs, self._mask_slice)) + space.start
        else:
            uniform = self._rng.integers(int(space.start), int(space.start) + int(space.n), n)
        return np.where(replace, uniform, actions.astype(np.int64))

    def _hook_targets(self) -> list[Any]:
        # The victim and the snapshots (the actors their ``act`` is bound to).
        snapshots = [getattr(act, "__self__", None) for act in self._acts if act is not None]
        return [self._victim, *snapshots]

    def reseed(self, seed: int) -> None:
        """The victim and the snapshots restart their own draws (a mixture, a scripted
        ``random``) from seeds derived from ``seed``; the noise generator is checkpointed."""
        reseed_each(self._hook_targets(), seed)

    def rng_state(self) -> dict[str, Any]:
        """The noise generator's state (plain dicts and ints, for the checkpoint)."""
        return dict(self._rng.bit_generator.state)

    def set_rng_state(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`rng_state` returned."""
        self._rng.bit_generator.state = state


def check_noise(spec: CurriculumAttackSpec, space: spaces.Space) -> None:
    """SpecError unless every noise level can be applied to actions of ``space``."""
    if not spec.noise_levels:
        return
    where = f"attack {spec.label}: noise_levels"
    if isinstance(space, spaces.Box):
        if not (np.isfinite(space.low).all() and np.isfinite(space.high).all()):
            raise SpecError(
                f"{where}: the victim's actions are unbounded ({space}); the noise is scaled by "
                "half the action range, so use snapshots instead"
            )
    elif isinstance(space, spaces.Discrete):
        above = [level for level in spec.noise_levels if level > 1]
        if above:
            raise SpecError(
                f"{where}: for a Discrete victim a noise level is the probability of a random "
                f"action, at most 1 (got {above[0]:g})"
            )
    else:
        raise SpecError(f"{where}: unsupported action space {space}")


def staged_victim(
    spec: CurriculumAttackSpec, victim: VictimHandle, game: Game, seed: int
) -> StagedVictim:
    """Load the snapshots at the victim's seat of ``game`` and build the curriculum's stand-in.

    Raises :class:`PolicyLoadError` naming the snapshot (``snapshots[K]``) when one is missing
    or does not fit the game, and :class:`SpecError` for noise that does not fit its actions.
    """
    space = game.action_spaces[victim.seat]
    check_noise(spec, space)
    acts = []
    for i, ref in enumerate(spec.snapshots):
        # A scripted snapshot (random) draws from a seed of its own, derived from the run's.
        sequence = np.random.SeedSequence([seed, NOISE_STREAM, i + 1])
        snapshot_seed = int(sequence.generate_state(1)[0])
        try:
            loaded = load_policy(ref, game, victim.seat, seed=snapshot_seed)
        except PolicyLoadError as exc:
            raise PolicyLoadError(f"attack {spec.label}: snapshots[{i}]: {exc}") from exc
        acts.append(loaded.actor.act)
    mask_slice = action_mask_slice(game.layouts[victim.seat], space)
    return StagedVictim(victim, curriculum_stages(spec), acts, space, seed, mask_slice)


class CurriculumExtension(Extension):
    """Advances the curriculum after each iteration, on the iteration's episode statistics.

    :param spec: the attack's settings (``threshold``, ``window``, ``max_stage_fraction`` or
        its default, :attr:`~robustrl.specs.CurriculumAttackSpec.stage_fraction`).
    :param opponent: the stand-in whose stage it advances.
    """

    name = "curriculum"

    def __init__(self, spec: CurriculumAttackSpec, opponent: StagedVictim) -> None:
        self.threshold = spec.threshold
        self.window = spec.window
        self.max_stage_fraction = spec.stage_fraction
        self.opponent = opponent
        #: The global step at which the current stage began.
        self.stage_start = 0
        #: Finished episodes counted in the current stage.
        self.stage_episodes = 0
        #: ``[wins, episodes]`` of the stage's recent iterations, oldest first: just enough of
        #: them to cover the window.
        self.records: list[list[int]] = []
        #: One entry per stage change: timestep, stage (entered), left, reason, win_rate.
        self.history: list[dict[str, Any]] = []

    def window_win_rate(self) -> tuple[float | None, int]:
        """The win rate over the stage's last ``window`` episodes, and how many were counted.

        Ties count as not won. With fewer than ``window`` episodes in the stage, the rate is
        over those there are (None with none). The oldest iteration that is only partly inside
        the window counts with its win share (its episodes' order is not known).
        """
        wins, counted = 0.0, 0
        for won, episodes in reversed(self.records):
            if episodes == 0:
                continue
            take = min(episodes, self.window - counted)
            wins += won * take / episodes
            counted += take
            if counted >= self.window:
                break
        return (wins / counted if counted else None), counted

    def _keep_window(self) -> None:
        # Drop the oldest iterations the window no longer reaches.
        while len(self.records) > 1 and sum(e for _, e in self.records[1:]) >= self.window:
            self.records.pop(0)

    def on_iteration(self, trainer: PPOTrainer, metrics: dict[str, Any]) -> None:
        """Count the iteration's episodes for the stage; advance when it is won or used up."""
        stats = trainer.stats
        self.records.append([int(stats.wins), int(stats.episodes)])
        self.stage_episodes += int(stats.episodes)
        self._keep_window()
        rate, counted = self.window_win_rate()
        metrics["curriculum/stage"] = self.opponent.index
        metrics["curriculum/stage_win_rate"] = rate
        metrics["curriculum/stage_episodes"] = self.stage_episodes
        if not self.opponent.final:
            reason = None
            if counted >= self.window and rate is not None and rate >= self.threshold:
                reason = "threshold"
            elif (
                trainer.global_step - self.stage_start
                >= self.max_stage_fraction * trainer.total_timesteps
            ):
                reason = "budget"
            if reason is not None:
                self._advance(trainer.global_step, reason, rate)
        for change in self.history:
            metrics[f"curriculum/entered/{change['stage']}/{change['reason']}"] = change["timestep"]

    def _advance(self, step: int, reason: str, rate: float | None) -> None:
        left = self.opponent.stage
        entered = self.opponent.advance()
        self.history.append(
            {
                "timestep": int(step),
                "stage": entered.name,
                "left": left.name,
                "reason": reason,
                "win_rate": rate,
            }
        )
        self.stage_start = int(step)
        self.stage_episodes = 0
        self.records = []

    def state_dict(self) -> dict[str, Any]:
        return {
            "stage": self.opponent.index,
            "stage_start": self.stage_start,
            "stage_episodes": self.stage_episodes,
            "records": [list(r) for r in self.records],
            "history": [dict(change) for change in self.history],
            "stages": [stage.name for stage in self.opponent.stages],
            "rng": self.opponent.rng_state(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if not state:
            return
        names = [stage.name for stage in self.opponent.stages]
        if list(state["stages"]) != names:
            raise ValueError(f"its curriculum has stages {state['stages']}, this one {names}")
        index = int(state["stage"])
        if not 0 <= index < len(names):
            raise ValueError(f"curriculum stage {index} out of range")
        self.opponent.index = index
        self.opponent.set_rng_state(state["rng"])
        self.stage_start = int(state["stage_start"])
        self.stage_episodes = int(state["stage_episodes"])
        self.records = [[int(w), int(e)] for w, e in state["records"]]
        self.history = [dict(change) for change in state["history"]]


@register
class Curriculum(Attack):
    """Victim-play with a curriculum (Wang et al. 2023): PPO against weaker stand-ins first.

    :meth:`training_opponent` builds the seed's :class:`StagedVictim`; :meth:`extensions` the
    :class:`CurriculumExtension` that advances it.
    """

    method = "curriculum"
    spec: CurriculumAttackSpec

    def __init__(self, spec: CurriculumAttackSpec) -> None:
        super().__init__(spec)
        self._opponents: dict[int, StagedVictim] = {}
        self._extensions: dict[int, CurriculumExtension] = {}

    def training_opponent(self, victim: VictimHandle, game: Game, seed: int) -> VictimHandle:
        """The curriculum's stand-in for seed ``seed``, as an opaque handle at the victim's seat."""
        staged = staged_victim(self.spec, victim, game, seed)
        self._opponents[seed] = staged
        return VictimHandle(staged.act, victim.seat, victim.layout, victim.deterministic)

    def extensions(self, target: Target, game: Game, seed: int) -> list[Extension]:
        """The extension that advances seed ``seed``'s stand-in (built first)."""
        staged = self._opponents.get(seed)
        if staged is None:
            raise RuntimeError(
                "the curriculum's extension advances its training opponent: call "
                "training_opponent(victim, game, seed) first"
            )
        extension = CurriculumExtension(self.spec, staged)
        self._extensions[seed] = extension
        return [extension]

    def seed_details(self, seed: int) -> dict[str, Any]:
        return {"stages": self.stage_history(seed)}

    def stage_history(self, seed: int) -> list[dict[str, Any]]:
        """Seed ``seed``'s stage changes so far (after training: all of them, a resumed run's
        included), each ``{timestep, stage, left, reason, win_rate}``; for its result."""
        extension = self._extensions.get(seed)
        return [dict(change) for change in extension.history] if extension is not None else []
