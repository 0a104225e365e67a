"""Spaces and output arrays shared by the single and the vector env."""

import string

import numpy as np
from gymnasium import spaces

from headstart_envs._native import Core

VIEW = 7
NUM_ACTIONS = 7
# Every mission the tasks produce is lowercase words ("pick up the blue ball"); the longest
# is DoorKey's, 54 characters.
MISSION_SPACE_ARGS = dict(min_length=1, max_length=64, charset=string.ascii_lowercase + " ")


def observation_space():
    """minigrid's observation space, with gymnasium's Text in place of its MissionSpace."""
    return spaces.Dict(
        {
            "image": spaces.Box(0, 255, (VIEW, VIEW, 3), np.uint8),
            "direction": spaces.Discrete(4),
            "mission": spaces.Text(**MISSION_SPACE_ARGS),
        }
    )


class Outputs:
    """The numpy arrays a Core writes every step (one row per env)."""

    __slots__ = ("image", "direction", "reward", "terminated", "truncated")

    def __init__(self, num_envs):
        self.image = np.zeros((num_envs, VIEW, VIEW, 3), np.uint8)
        self.direction = np.zeros(num_envs, np.int64)
        self.reward = np.zeros(num_envs, np.float64)
        self.terminated = np.zeros(num_envs, np.bool_)
        self.truncated = np.zeros(num_envs, np.bool_)


def make_core(task, num_envs, rng, action_order, max_steps, autoreset):
    if not isinstance(num_envs, int) or isinstance(num_envs, bool) or num_envs < 1:
        raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
    out = Outputs(num_envs)
    core = Core(
        task, num_envs, rng, action_order, max_steps, autoreset,
        out.image, out.direction, out.reward, out.terminated, out.truncated,
    )
    return core, out
