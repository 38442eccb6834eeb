"""segctl: learning to balance a two-wheeled segway with actor-critic reinforcement learning.

Importing segctl registers the Gymnasium environment `segctl/Segway-v0`.
"""

from __future__ import annotations

__version__ = "0.1.0"

ENV_ID = "segctl/Segway-v0"


def _register_env() -> None:
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="segctl.segway.env:SegwayEnv")


_register_env()
