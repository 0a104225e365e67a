"""headstart's Rust MiniGrid port as gymnasium environments.

The port is bit-identical to minigrid 3.2.0 for the same seeds (docs/MINIGRID.md). Importing
this package registers one gymnasium id per task, ``headstart/<name>-v0`` (``ENV_IDS``), so

    import gymnasium, headstart_envs
    env = gymnasium.make("headstart/O1Dlhb-v0")                 # minigrid-compatible Env
    envs = headstart_envs.VectorEnv("O1Dlhb", num_envs=16, seed=0)  # batched, stepped in Rust

``gymnasium.make("headstart_envs:headstart/O1Dlhb-v0")`` imports the package itself.
"""

from headstart_envs._registration import ENV_IDS, register_envs
from headstart_envs.env import MiniGridEnv
from headstart_envs.vector import VectorEnv

register_envs()

__all__ = ["ENV_IDS", "MiniGridEnv", "VectorEnv", "register_envs"]
