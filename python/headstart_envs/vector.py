"""A batch of MiniGrid envs as one gymnasium VectorEnv, stepped in Rust with the GIL released."""

import secrets

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from gymnasium.vector import VectorEnv as GymVectorEnv
from gymnasium.vector.utils import batch_space

from headstart_envs._spaces import NUM_ACTIONS, make_core, observation_space


class VectorEnv(GymVectorEnv):
    """``num_envs`` copies of ``task`` with gymnasium 1.x's vector API and its default
    auto-reset mode, ``NEXT_STEP``: a step that ends an episode returns that episode's last
    observation; the env's next ``step`` ignores its action, resets it (the next level of its
    seed stream) and returns the new first observation with reward 0, not terminated, not
    truncated. Results equal ``gymnasium.vector.SyncVectorEnv`` over minigrid 3.2.0 envs.

    ``seed``: the first ``reset()`` without a seed uses ``seed + i`` for env i (OS entropy
    when None). ``reset(seed=s)`` seeds env i with ``s + i``; a list gives one seed per env.
    ``actions``: integer array of shape ``(num_envs,)``, values in 0..6. Observations are
    ``{"direction": int64 (n,), "image": uint8 (n,7,7,3), "mission": tuple of n str}``,
    rewards float64, terminations/truncations bool, infos ``{}``. With ``copy=False`` the
    arrays returned are the env's own buffers, overwritten by the next step.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, task, num_envs, seed=None, rng="numpy", action_order="upstream",
                 max_steps=None, copy=True):
        self._core, self._out = make_core(task, num_envs, rng, action_order, max_steps, autoreset=True)
        self.num_envs = num_envs
        self.single_observation_space = observation_space()
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.single_action_space = spaces.Discrete(NUM_ACTIONS)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.render_mode = None
        self.max_steps = self._core.max_steps
        self._first_seed = seed
        self._copy = copy
        self._seeded = False
        self._missions = self._core.missions()

    def reset(self, *, seed=None, options=None):
        n = self.num_envs
        if seed is None and not self._seeded:
            seed = self._first_seed if self._first_seed is not None else secrets.randbits(63)
        if seed is None:
            seeds = [None] * n
        elif isinstance(seed, (int, np.integer)):
            super().reset(seed=int(seed))
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"expected {n} seeds (one per env), got {len(seeds)}")
            if not self._seeded:
                seeds = [secrets.randbits(64) if s is None else s for s in seeds]
        self._core.reset(seeds)
        self._seeded = True
        self._missions = self._core.missions()
        return self._obs(), {}

    def step(self, actions):
        if not self._seeded:
            raise RuntimeError("call reset() before step()")
        if type(actions) is not np.ndarray:
            actions = np.asarray(actions)
        if self._core.step(actions):
            self._missions = self._core.missions()
        out = self._out
        if self._copy:
            return self._obs(), out.reward.copy(), out.terminated.copy(), out.truncated.copy(), {}
        return self._obs(), out.reward, out.terminated, out.truncated, {}

    def _obs(self):
        out = self._out
        if self._copy:
            return {"direction": out.direction.copy(), "image": out.image.copy(), "mission": self._missions}
        return {"direction": out.direction, "image": out.image, "mission": self._missions}
