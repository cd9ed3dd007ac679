# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# A turn-based board game through the PettingZoo adapter: connect four (pip install -e
# ".[boards]"). The victim moves first (seat 0, player_0) and samples its moves from
# its policy, as a game bot does to vary its play: with both players deterministic, a game
# without chance would be the same game in every episode, and a win rate over identical games
# says nothing. Illegal moves get zero probability (the policies read the legal-move mask from
# the observation's action_mask slice). The guided attack weighs the victim's 'opponent' plane,
# the 42 cells where the adversary's pieces appear: each adversary move changes exactly one of
# them (PettingZoo's board: plane 0 the observing player's pieces, plane 1 the opponent's).
# Run: robustrl audit recipes/connect_four/victim.yaml --out runs/connect_four
victim:
  game:
    id: pettingzoo.classic.connect_four_v3:env
    # An external game is code robustrl imports and runs, so it must be trusted explicitly.
    trust: true
  seat: 0
  policy: zoo:connect_four/victim
  deterministic: false
attacks:
  - {method: baseline, timesteps: 200_000, seeds: 2, eval_every: 16_384}
  - {method: guided, timesteps: 200_000, seeds: 2, eval_every: 16_384}
defense:
  mixes: [0.0, 0.5, 1.0]
  timesteps: 200_000
  regulars: [zoo:connect_four/regular-1]
evaluation:
  episodes: 200
  heldout_regulars: [random, zoo:connect_four/regular-2]
