"""The gymnasium ids, one per task the Rust port knows (its task table is the source)."""

import gymnasium

from headstart_envs._native import tasks

NAMESPACE = "headstart"

# name: the paper's alias (O1Dlhb, O2Dlh, MN7S8, MN12S10) or the minigrid id without
# "MiniGrid-" and "-v0" (DoorKey-5x5, ...).
ENV_IDS = tuple(f"{NAMESPACE}/{name}-v0" for name, _, _ in tasks())


def register_envs():
    """Registers every task (idempotent). kwargs of ``gymnasium.make`` reach the env:
    ``rng`` ("numpy" | "gym021"), ``action_order`` ("upstream" | "paper"), ``max_steps``."""
    for env_id, (_, gym_id, _) in zip(ENV_IDS, tasks()):
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(
            id=env_id,
            entry_point="headstart_envs.env:MiniGridEnv",
            vector_entry_point="headstart_envs.vector:VectorEnv",
            kwargs={"task": gym_id},
        )
