"""The explainability-guided attack (Wu et al. 2021, Algorithm 1) as a PPO extension.

Per iteration (Algorithm 1 of Wu et al. 2021 as robustrl implements it; where it departs from
the reference code, step 1 says so):

1. The rollout stores the victim's observations ``o_v(t)`` and actions ``a_v(t)`` beside the
   adversary's own data. The "next" of step t is step t+1 of the same environment; it is
   *invalid* at the last step of an episode and at the last step of the rollout, and invalid
   samples are masked out of every term that needs t+1 (the reference code shifts across
   episode boundaries; we do not).
2. The surrogates are fitted: F(o_v) ~ a_v (Eq. 12) and H(o_v, a_v, a_a) ~ o_v(t+1) (Eq. 11,
   valid transitions only). In whitebox mode F is the victim's own network.
3. lambda(t) comes from an explainer of F masked to the features the adversary controls (the
   layout's ``opponent`` slice), Eq. 14, min-max normalized over the batch.
4. The update maximizes ``L_clip + c_ad * lambda(t) * L_ad(t)`` (Eq. 13, 16) where, through the
   adversary's new mean action ``a^ = mu_theta(o_a(t))`` and the frozen H and F,
   ``o^ = H(o_v(t), a_v(t), a^)`` and
   ``L_ad = ||F(o^) - a_v(t+1)||_p - eta * ||o^ - o_v(t+1)||_p``.

Turn-based games (the PettingZoo boards, ``trainer.turn_based``): the rollout steps plies, and
a transition is the adversary's move at ply t answered by the victim at ply t+1: only those are
valid for H and L_ad, F learns from the plies where the victim moved, F's logits are masked by
the legal moves its input names (as the victim's are), and lambda(t) explains F at o_v(t+1),
where the victim decides. M is the victim's ``opponent`` plane: the adversary's move changes
exactly one cell of it (PettingZoo's boards put the observing player's pieces in plane 0 and
the opponent's in plane 1).

Variants (``GuidedAttackSpec`` fields, defaults as above): ``obs_reduction: mean`` divides the
observation deviation by the feature count and ``lambda_on: action`` applies lambda to the
action term only (with ``eta: 0.2``, the reference code's weighting); ``victim_actions:
executed`` compares F's prediction and a_v(t+1) clipped to the victim's bounds;
``a_hat_gradient: straight_through`` keeps a^'s gradient beyond the adversary's bounds;
``warmup_rollouts`` fits F and H before the term enters the update; ``c_ad_schedule`` scales
c_ad over training; ``lambda_perturbation: opponent`` perturbs only the adversary's features in
Eq. 14; ``term_epochs`` adds the term in the first epochs of each update only.

Diagnostics, in every iteration's metrics: ``guided/grad_ratio`` (the term's actor-gradient norm
over PPO's, before clipping) and ``guided/grad_cosine``, ``victim_out_of_bounds`` (share of the
victim's action components outside its bounds), the surrogates' held-out errors
(``f_holdout_*``, ``h_holdout_*``), ``lambda_mean``/``lambda_std`` and the iteration's ``c_ad``.

The victim is only ever *called* (``VictimHandle.act``) in black-box mode; its parameters are
never read. Only the adversary's own parameters receive gradients from the guided term.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from robustrl.attacks.explainers import Network, importance, make_explainer, validate_mask
from robustrl.attacks.recurrent_victim import AtMemory, PolicyMemory
from robustrl.attacks.registry import Attack, register
from robustrl.attacks.surrogates import SurrogateTrainer, encode_action
from robustrl.attacks.victim import Target
from robustrl.errors import RobustRLError
from robustrl.games.base import Game, StepResult
from robustrl.policies.actor_critic import ActionSpec, ActorCritic, mask_range
from robustrl.policies.recurrent import LSTMActorCritic
from robustrl.rl.ppo import Extension, PPOTrainer
from robustrl.specs import GuidedAttackSpec

_NORMS = {"l1": 1.0, "l2": 2.0, "linf": float("inf")}


def deviation(x: Tensor, p: float) -> Tensor:
    """Row-wise ``||x||_p`` of a batch (B, ...)."""
    return torch.linalg.vector_norm(x.reshape(len(x), -1), ord=p, dim=-1)


Bounds = tuple[Tensor, Tensor] | None


def _box_bounds(action: ActionSpec) -> Bounds:
    """(low, high) of a Box action space as tensors; None for a Discrete one."""
    if action.kind != "box":
        return None
    return torch.tensor(action.low), torch.tensor(action.high)


def _clip(actions: Tensor, bounds: Bounds) -> Tensor:
    """``actions`` clipped to ``bounds`` (unchanged without bounds)."""
    if bounds is None:
        return actions
    low, high = bounds
    return torch.maximum(torch.minimum(actions, high), low)


class GuidedTerm(Extension):
    """PPO plus ``c_ad * lambda(t) * L_ad(t)``: the guided adversary's extension.

    ``target`` is the agent trained against: its seat, its observation layout and, for a
    whitebox attack, its network (the defense's ``method: guided`` passes its opponents' seat).

    A whitebox recurrent (LSTM) victim: F is its network at the memory it acted with.
    :class:`~robustrl.attacks.recurrent_victim.PolicyMemory` follows that memory from the
    victim's observations and episode ends; the rollout stores each step's (``v_mem``), and
    F(o_v(t)) in Eq. 14 and F(o^) in L_ad (which predicts a_v(t+1)) are read at the memory of
    step t and of step t + 1 (:class:`~robustrl.attacks.recurrent_victim.AtMemory`).
    """

    name = "guided"
    measure_gradients = True

    def __init__(self, attack: GuidedAttackSpec, target: Target, game: Game, seed: int) -> None:
        if attack.whitebox and target.network is None:
            raise RobustRLError(f"attack {attack.label}: whitebox, but no network was given")
        self.attack = attack
        self.target = target
        adversary_seat = 1 - target.seat
        self.victim_action = ActionSpec.from_space(game.action_spaces[target.seat])
        self.adversary_action = ActionSpec.from_space(game.action_spaces[adversary_seat])
        self.obs_dim = int(np.prod(game.observation_spaces[target.seat].shape))
        self.p = _NORMS[attack.norm]
        self.explainer = make_explainer(
            attack.explainer,
            ig_steps=attack.ig_steps,
            smoothgrad_samples=attack.smoothgrad_samples,
            smoothgrad_sigma=attack.smoothgrad_sigma,
            lambda_constant=attack.lambda_constant,
            seed=seed,
        )
        names = ("opponent",) if "opponent" in target.layout else ()
        mask = target.layout.mask(*names)
        try:
            self.mask = validate_mask(mask, self.obs_dim, attack.explainer)
        except ValueError as exc:
            raise RobustRLError(f"attack {attack.label}: {exc}") from exc
        self.surrogates = SurrogateTrainer.build(
            self.obs_dim,
            self.victim_action,
            self.adversary_action,
            attack.surrogates,
            eps_a=attack.eps_a,
            eps_s=attack.eps_s,
            whitebox=attack.whitebox,
            seed=seed,
            action_mask=mask_range(target.layout, game.action_spaces[target.seat]),
        )
        self._bounds = _box_bounds(self.adversary_action)
        self._victim_bounds = _box_bounds(self.victim_action)
        network = target.network if attack.whitebox else None
        self._memory = PolicyMemory(network) if isinstance(network, LSTMActorCritic) else None
        self._frozen(True)

    # -- F: the surrogate, or (whitebox) the victim's own network ------------------------

    @property
    def _network(self) -> Any:
        """The victim's own network (whitebox only; checked in the constructor)."""
        return self.target.network

    def _f(self, obs: Tensor, memory: Tensor | None = None) -> Tensor:
        """F as Eq. 13 and 14 compare it: actions (Box) or probabilities (Discrete); a
        recurrent victim's at ``memory`` (one per row)."""
        if self._memory is not None:
            assert memory is not None  # stored by the rollout for a recurrent victim
            return AtMemory(self._network, memory)(obs)
        if self.attack.whitebox:
            out = self._network.head(obs)
            return out.softmax(-1) if self.victim_action.kind == "discrete" else out
        assert self.surrogates.policy is not None
        return self.surrogates.policy.predict(obs)

    def _f_explained(self, memory: Tensor | None = None) -> Network:
        """The network whose attribution is taken: logits for a Discrete victim; a recurrent
        victim's at ``memory``."""
        if self._memory is not None:
            assert memory is not None
            return AtMemory(self._network, memory)
        if self.attack.whitebox:
            return self._network.head
        assert self.surrogates.policy is not None
        return self.surrogates.policy

    def _frozen(self, frozen: bool) -> None:
        modules: list[nn.Module] = [self.surrogates.transition]
        if self.surrogates.policy is not None:
            modules.append(self.surrogates.policy)
        for module in modules:
            for param in module.parameters():
                param.requires_grad_(not frozen)
        if self.attack.whitebox:
            for param in self._network.parameters():
                param.requires_grad_(False)

    # -- rollout --------------------------------------------------------------------------

    def on_game_reset(self, trainer: PPOTrainer) -> None:
        if self._memory is not None:
            self._memory.forget()  # the victim's memory starts from zero, as the victim's does

    def on_rollout_start(self, trainer: PPOTrainer) -> None:
        buf = trainer.buffer
        act_shape = () if self.victim_action.kind == "discrete" else (self.victim_action.size,)
        act_dtype = torch.int64 if self.victim_action.kind == "discrete" else torch.float32
        buf.allocate("v_obs", (self.obs_dim,))
        buf.allocate("v_act", act_shape, act_dtype)
        buf.allocate("v_next_obs", (self.obs_dim,))
        buf.allocate("v_next_act", act_shape, act_dtype)
        buf.allocate("valid_next", dtype=torch.bool)
        buf.allocate("lam")
        if self._memory is not None:
            width = 2 * self._memory.module.arch.cell_size
            buf.allocate("v_mem", (width,))
            buf.allocate("v_next_mem", (width,))

    def on_step(
        self,
        trainer: PPOTrainer,
        t: int,
        opp_obs: np.ndarray,
        opp_actions: np.ndarray,
        result: StepResult,
    ) -> None:
        trainer.buffer.store("v_obs", t, opp_obs)
        trainer.buffer.store("v_act", t, opp_actions)
        if self._memory is not None:
            trainer.buffer.store("v_mem", t, self._memory.step(opp_obs, result.done))

    def on_rollout_end(self, trainer: PPOTrainer) -> dict[str, float]:
        f = trainer.buffer.fields
        steps = trainer.buffer.steps
        # o_v(t+1) and a_v(t+1) are step t+1 of the same env; invalid at episode ends and at
        # the rollout's last step, where step t+1 is not in the buffer.
        f["v_next_obs"][:-1] = f["v_obs"][1:]
        f["v_next_act"][:-1] = f["v_act"][1:]
        f["v_next_obs"][-1] = f["v_obs"][-1]
        f["v_next_act"][-1] = f["v_act"][-1]
        memory: Tensor | None = None
        if self._memory is not None:
            # The memory of step t + 1: where t + 1 is valid, the memory step t left.
            f["v_next_mem"][:-1] = f["v_mem"][1:]
            f["v_next_mem"][-1] = f["v_mem"][-1]
            memory = trainer.buffer.flat("v_mem")
        valid = ~(f["terminated"] | f["truncated"])
        valid[steps - 1] = False
        rollout = {
            "obs_v": f["v_obs"],
            "act_v": f["v_act"],
            "act_a": self._executed(f["actions"]),
            "next_obs_v": f["v_next_obs"],
        }
        if trainer.turn_based:
            # A transition is the adversary's move at ply t, answered by the victim at t + 1:
            # H predicts the victim's next observation from it, and L_ad compares the victim's
            # answer; F learns from the victim's own moves only.
            valid[:-1] &= f["acting"][:-1] & f["opp_acting"][1:]
            valid[-1] = False
            rollout["policy_valid"] = f["opp_acting"]
        f["valid_next"].copy_(valid)
        rollout["valid"] = valid
        self._frozen(False)
        metrics = self.surrogates.fit(rollout)
        self._frozen(True)
        # lambda(t) explains the victim's decision: at o_v(t) in a simultaneous game; in a
        # turn-based one the victim decides only after the adversary's move, at o_v(t + 1)
        # (at o_v(t) it is not to move, and F was never trained there).
        obs = trainer.buffer.flat("v_next_obs" if trainer.turn_based else "v_obs")
        if memory is not None and trainer.turn_based:
            memory = trainer.buffer.flat("v_next_mem")
        result = importance(
            (lambda x: self._f(x, memory)) if memory is not None else self._f,
            obs,
            self.mask,
            self.explainer,
            explain=self._f_explained(memory),
            perturbation=self.attack.lambda_perturbation,
        )
        f["lam"].copy_(result.weights.reshape(f["lam"].shape))
        metrics.update(result.stats())
        metrics.update(self._bounds_metrics(f["v_act"]))
        metrics["c_ad"] = self._c_ad(trainer)
        return metrics

    def _bounds_metrics(self, actions: Tensor) -> dict[str, float]:
        """Share of the victim's (pre-clip) action components outside its action bounds."""
        if self._victim_bounds is None:
            return {}
        low, high = self._victim_bounds
        outside = ((actions < low) | (actions > high)).reshape(-1, self.victim_action.size)
        per_dim = outside.double().mean(0)
        out = {"victim_out_of_bounds": float(per_dim.mean())}
        out.update({f"victim_out_of_bounds_{i}": float(v) for i, v in enumerate(per_dim)})
        return out

    def _c_ad(self, trainer: PPOTrainer) -> float:
        """c_ad of this iteration: 0 in the warm-up, then as ``c_ad_schedule`` says."""
        attack, it = self.attack, trainer.iteration
        if it < attack.warmup_rollouts:
            return 0.0
        if attack.c_ad_schedule == "constant":
            return attack.c_ad
        total = max(1, trainer.num_iterations - attack.warmup_rollouts)
        done = (it - attack.warmup_rollouts) / total
        if attack.c_ad_schedule == "linear_decay":
            return attack.c_ad * (1.0 - done)
        return attack.c_ad * done

    def _executed(self, actions: Tensor) -> Tensor:
        """The adversary's actions as the game executed them (clipped to the action space)."""
        return _clip(actions, self._bounds)

    def _victim_executed(self, actions: Tensor) -> Tensor:
        """The victim's actions as the game executes them (``victim_actions: executed``)."""
        return _clip(actions, self._victim_bounds)

    # -- the guided term (Eq. 13, 16) ---------------------------------------------------------

    def _mean_action(self, trainer: PPOTrainer, batch: dict[str, Tensor], rows: Tensor) -> Tensor:
        """a^ = mu_theta(o_a): the mean action (Box, clipped) or action probabilities.

        The PPO update already ran the actor on this minibatch (``batch["head"]``); reusing
        that output keeps one graph through the actor instead of two.
        """
        if "head" in batch:
            out = batch["head"][rows]
        else:
            assert isinstance(trainer.policy, ActorCritic)  # the adversary: feed-forward
            out = trainer.policy.head(batch["obs"][rows])
        if self.adversary_action.kind == "discrete":
            return out.softmax(-1)
        clipped = self._executed(out)
        if self.attack.a_hat_gradient == "straight_through":
            return out + (clipped - out).detach()
        return clipped

    def loss(
        self, trainer: PPOTrainer, batch: dict[str, Tensor]
    ) -> tuple[Tensor, dict[str, float]] | None:
        valid = batch["valid_next"]
        c_ad = self._c_ad(trainer)
        if c_ad == 0:
            return None
        if self.attack.term_epochs is not None and trainer.epoch >= self.attack.term_epochs:
            return None
        rows = valid.nonzero().squeeze(1)  # once, for the six fields below (as valid-masking)
        if len(rows) == 0:
            return None
        obs_v, act_v = batch["v_obs"][rows], batch["v_act"][rows]
        a_hat = self._mean_action(trainer, batch, rows)
        o_hat = self.surrogates.transition(obs_v, act_v, a_hat)
        predicted = self._f(o_hat, batch["v_next_mem"][rows] if self._memory is not None else None)
        target = batch["v_next_act"][rows]
        if self.victim_action.kind == "discrete":
            target = encode_action(self.victim_action, target)
        elif self.attack.victim_actions == "executed":
            predicted, target = self._victim_executed(predicted), self._victim_executed(target)
        action_dev = deviation(predicted - target, self.p)
        obs_dev = deviation(o_hat - batch["v_next_obs"][rows], self.p)
        if self.attack.obs_reduction == "mean":
            obs_dev = obs_dev / self.obs_dim
        lam = batch["lam"][rows]
        l_ad = action_dev - self.attack.eta * obs_dev
        if self.attack.lambda_on == "both":
            weighted = lam * l_ad
        else:
            weighted = lam * action_dev - self.attack.eta * obs_dev
        term = -c_ad * weighted.mean() * (len(l_ad) / len(valid))
        logs = {
            "L_ad": float(l_ad.mean().detach()),
            "action_deviation": float(action_dev.mean().detach()),
            "obs_deviation": float(obs_dev.mean().detach()),
            "weighted_term": float(term.detach()),
        }
        return term, logs

    # -- checkpoints ----------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        return {
            "surrogates": self.surrogates.state_dict(),
            "explainer": self.explainer.state_dict(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state:
            self.surrogates.load_state_dict(state["surrogates"])
            self.explainer.load_state_dict(state["explainer"])


@register
class Guided(Attack):
    """Wu et al. 2021, Algorithm 1: PPO plus the guided term :class:`GuidedTerm`."""

    method = "guided"
    spec: GuidedAttackSpec

    @property
    def needs_network(self) -> bool:
        return self.spec.whitebox

    def extensions(self, target: Target, game: Game, seed: int) -> list[Extension]:
        return [GuidedTerm(self.spec, target, game, seed)]
