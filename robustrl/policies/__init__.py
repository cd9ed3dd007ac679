"""Policies: actor-critic networks, loading and saving, and the shipped zoo."""
