"""Attacks on a frozen victim: the PPO baseline and the guided attack (Wu et al. 2021).

Submodules are imported on demand (``robustrl.attacks.explainers``,
``robustrl.attacks.surrogates``, ...); this package imports nothing heavy itself.
"""
