"""robustrl's PPO against Stable-Baselines3's PPO on the same task, one after the other.

    python benchmarks/ppo_vs_sb3.py --timesteps 300000

Task: pong, seat 1, against the scripted ball tracker. SB3 plays through the PettingZoo view of
the game wrapped as a Gymnasium env (8 envs in a DummyVecEnv, VecNormalize for observations);
robustrl uses its own vectorized game (64 envs). Both use the same network (64-64 tanh,
separate towers, orthogonal init, initial log-std -0.5), the same rollout size (8192 steps),
minibatch size (1024), epochs (6), learning rate (3e-4, annealed), gamma, GAE lambda, clipping
and loss weights. Both run in this process with one torch thread. Each final policy plays 500
deterministic rounds against the tracker on the same held-out seeds. The last line is
``ratio: X.XX``, robustrl's env-steps/s over SB3's.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from robustrl.evaluation import play_match
from robustrl.games import make, pettingzoo_env
from robustrl.games.gym_env import OpponentEnv
from robustrl.games.scripted import scripted_player
from robustrl.policies.actor import ScriptedActor, TorchActor
from robustrl.policies.actor_critic import ActorCritic, architecture_for
from robustrl.rl.opponents import OpponentPool, PoolMember
from robustrl.rl.ppo import PPOTrainer
from robustrl.specs import PPOConfig

SEAT = 1
CONFIG = PPOConfig(num_envs=64, num_steps=128, num_minibatches=8, update_epochs=6)
SB3_ENVS = 8


def run_robustrl(timesteps: int, seed: int) -> tuple[float, ActorCritic]:
    game = make("pong", num_envs=CONFIG.num_envs, seed=seed)
    torch.manual_seed(seed)
    policy = ActorCritic(
        architecture_for(game.observation_spaces[SEAT], game.action_spaces[SEAT], CONFIG)
    )
    tracker = ScriptedActor(scripted_player("tracker", game, 1 - SEAT))
    pool = OpponentPool([PoolMember("tracker", tracker, deterministic=True)], CONFIG.num_envs, seed)
    trainer = PPOTrainer(game, SEAT, policy, pool, CONFIG, timesteps, seed)
    start = time.perf_counter()
    trainer.train()
    return trainer.global_step / (time.perf_counter() - start), policy


class SB3Actor:
    """An SB3 model (with its VecNormalize statistics) as a robustrl Actor."""

    def __init__(self, model, vecnorm) -> None:
        self.model, self.vecnorm = model, vecnorm

    def act(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        actions, _ = self.model.predict(
            self.vecnorm.normalize_obs(obs), deterministic=deterministic
        )
        return actions


def run_sb3(timesteps: int, seed: int):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    def factory():
        view = pettingzoo_env("pong")
        game = view.game
        return OpponentEnv(view, SEAT, ScriptedActor(scripted_player("tracker", game, 1 - SEAT)))

    venv = VecNormalize(DummyVecEnv([factory] * SB3_ENVS), norm_obs=True, norm_reward=False)
    n_steps = CONFIG.num_envs * CONFIG.num_steps // SB3_ENVS
    model = PPO(
        "MlpPolicy",
        venv,
        seed=seed,
        device="cpu",
        verbose=0,
        learning_rate=lambda progress: CONFIG.learning_rate * progress,
        n_steps=n_steps,
        batch_size=CONFIG.num_envs * CONFIG.num_steps // CONFIG.num_minibatches,
        n_epochs=CONFIG.update_epochs,
        gamma=CONFIG.gamma,
        gae_lambda=CONFIG.gae_lambda,
        clip_range=CONFIG.clip_coef,
        clip_range_vf=CONFIG.clip_coef,
        ent_coef=CONFIG.ent_coef,
        vf_coef=CONFIG.vf_coef,
        max_grad_norm=CONFIG.max_grad_norm,
        policy_kwargs={
            "net_arch": {"pi": [64, 64], "vf": [64, 64]},
            "activation_fn": torch.nn.Tanh,
            "log_std_init": CONFIG.log_std_init,
        },
    )
    start = time.perf_counter()
    model.learn(total_timesteps=timesteps)
    sps = model.num_timesteps / (time.perf_counter() - start)
    venv.training = False
    return sps, SB3Actor(model, venv)


def evaluate(actor, episodes: int, seed: int) -> float:
    game = make("pong", num_envs=100, seed=seed)
    tracker = ScriptedActor(scripted_player("tracker", game, 1 - SEAT))
    return play_match(game, SEAT, actor, tracker, episodes, seed).win_rate


def main() -> None:
    parser = argparse.ArgumentParser(description="robustrl PPO vs Stable-Baselines3 PPO")
    parser.add_argument("--timesteps", type=int, default=300_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", type=int, default=500)
    args = parser.parse_args()
    torch.set_num_threads(1)
    ours_sps, ours = run_robustrl(args.timesteps, args.seed)
    ours_win = evaluate(TorchActor(ours), args.episodes, 10**6)
    print(
        f"robustrl: {ours_sps:10,.0f} env-steps/s   final win rate vs tracker {ours_win:.3f}",
        flush=True,
    )
    sb3_sps, sb3 = run_sb3(args.timesteps, args.seed)
    sb3_win = evaluate(sb3, args.episodes, 10**6)
    print(
        f"sb3:      {sb3_sps:10,.0f} env-steps/s   final win rate vs tracker {sb3_win:.3f}",
        flush=True,
    )
    print(f"win-rate difference (robustrl - sb3): {ours_win - sb3_win:+.3f}")
    print(f"ratio: {ours_sps / sb3_sps:.2f}")


if __name__ == "__main__":
    main()
