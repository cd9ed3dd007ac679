"""Fine-tune a trained agent (zoo:NAME or a .safetensors file) against a weighted pool.

    python scripts/finetune_zoo.py zoo:you_shall_not_pass-ant/victim \
        --opponent passive:0.4 --opponent random:0.2 \
        --opponent zoo:you_shall_not_pass-ant/regular-1:0.4 \
        --timesteps 2000000 --out runs/zoo/ysnp-ant-runner-ft

Resumable: run it again with the same arguments and it continues from the checkpoints in
``--out``. Writes ``OUT/agent.safetensors`` with a card that keeps the agent's earlier training
record under ``training.previous``; install it with ``scripts/zoo.py install``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from robustrl.defenses.retrain import pool_members, retrain_policy
from robustrl.games import make
from robustrl.policies.io import card_path, load_policy, read_card, save_policy
from robustrl.policies.zoo import get_agent
from robustrl.specs import GameSpec, PPOConfig


def _opponent(text: str) -> tuple[str, float]:
    ref, _, weight = text.rpartition(":")
    return ref, float(weight)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policy")
    parser.add_argument("--seat", type=int, default=None)
    parser.add_argument("--opponent", action="append", type=_opponent, required=True)
    parser.add_argument("--timesteps", type=int, default=2_000_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--learning-rate", type=float, default=3e-4)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()

    if args.policy.startswith("zoo:"):
        card_game = get_agent(args.policy).card["game"]
    else:  # a .safetensors file: its card names the game
        card_game = read_card(card_path(Path(args.policy))).game
    game_spec = GameSpec.model_validate(card_game)
    game = make(game_spec, num_envs=2)
    seat = args.seat if args.seat is not None else 0
    loaded = load_policy(args.policy, game, seat)
    if args.seat is None and loaded.seat is not None:
        seat = loaded.seat
    assert loaded.module is not None and loaded.card is not None
    previous = loaded.card.training
    ppo = PPOConfig.model_validate({**previous.get("ppo", {}), "learning_rate": args.learning_rate})
    entries = []
    for ref, weight in args.opponent:
        entries.append((ref, load_policy(ref, game, 1 - seat, seed=args.seed).actor, weight))
    policy, result = retrain_policy(
        loaded.module,
        game_spec,
        seat,
        pool_members(entries),
        ppo,
        args.timesteps,
        args.seed,
        args.out,
        label=f"fine-tune {args.policy}",
    )
    card = loaded.card.model_copy(
        update={
            "training": {
                "method": "finetune",
                "timesteps": int(previous.get("timesteps", 0)) + result.timesteps,
                "seed": args.seed,
                "ppo": ppo.model_dump(mode="json"),
                "pool": {"opponents": {ref: w for ref, w in args.opponent}},
                "finetune_timesteps": result.timesteps,
                "previous": previous,
            },
            "evaluation": {},
        }
    )
    path = save_policy(policy, args.out / "agent.safetensors", card)
    print(f"{path}: {result.timesteps:,} steps in {result.wall_s:.0f} s")


if __name__ == "__main__":
    main()
