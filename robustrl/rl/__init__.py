"""The PPO engine: rollouts, GAE, the clipped update, extra loss terms, self-play."""
