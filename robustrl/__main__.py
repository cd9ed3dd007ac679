"""``python -m robustrl``: the same as the ``robustrl`` command."""

from robustrl.cli import entrypoint

entrypoint()
