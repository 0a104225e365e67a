"""One MiniGrid env with minigrid 3.2.0's gymnasium interface."""

import secrets

import gymnasium as gym
from gymnasium import spaces

from headstart_envs._spaces import NUM_ACTIONS, make_core, observation_space


class MiniGridEnv(gym.Env):
    """What ``gymnasium.make("MiniGrid-...")`` returns, stepped in Rust: the same
    observations (image, direction, mission), rewards (an int 0 when nothing was earned, as
    minigrid), terminated/truncated and empty infos, for the same seeds.

    ``rng="gym021"`` draws levels as the paper's gym 0.21 ``env.seed(s); env.reset()`` did;
    ``action_order="paper"`` takes the paper's action indices (3 toggle, 4 pickup, 5 drop).
    No rendering.
    """

    metadata = {"render_modes": [], "render_fps": 10}

    def __init__(self, task, rng="numpy", action_order="upstream", max_steps=None, render_mode=None):
        if render_mode is not None:
            raise ValueError(f"render_mode {render_mode!r} is not supported (headstart_envs renders nothing)")
        self._core, self._out = make_core(task, 1, rng, action_order, max_steps, autoreset=False)
        self.observation_space = observation_space()
        self.action_space = spaces.Discrete(NUM_ACTIONS)
        self.render_mode = None
        self.max_steps = self._core.max_steps
        self._seeded = False
        self._mission = self._core.missions()[0]

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if seed is None and not self._seeded:
            # minigrid seeds its first unseeded reset from OS entropy; so does this
            seed = secrets.randbits(64)
        self._core.reset([seed])
        self._seeded = True
        self._mission = self._core.missions()[0]
        return self._obs(), {}

    def step(self, action):
        if not self._seeded:
            raise gym.error.ResetNeeded("call reset() before step()")
        self._core.step_one(action)
        out = self._out
        reward = float(out.reward[0]) or 0
        return self._obs(), reward, bool(out.terminated[0]), bool(out.truncated[0]), {}

    def _obs(self):
        return {
            "image": self._out.image[0].copy(),
            "direction": int(self._out.direction[0]),
            "mission": self._mission,
        }
