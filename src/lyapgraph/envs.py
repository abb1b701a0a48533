"""The 'stabilize node x*' task as a gymnasium env and as a vectorized SB3 VecEnv.

Both step the physics through :func:`lyapgraph.system.step`. The action is the normalized control
a in [-1, 1]^2 (SB3 recommends a symmetric unit box); the plant receives u = u_max * clip(a), which
is exactly the paper's saturation |u_i| <= u_max. The observation is x / bound (paper: the states
are normalized from [-5, 5]^2 to [-1, 1]^2); it is not clipped, since a state may wander outside
the box during training. The reward is the paper's R = -w_x e^T e - w_u u^T u with e = x - x* in
raw units, evaluated at the state the action is applied in.

:class:`NodeVecEnv` gives the same transitions as ``DummyVecEnv([NodeEnv] * n)`` for the same seeds
(env i seeded with seed + i, auto-reset with ``terminal_observation`` and ``TimeLimit.truncated``),
but steps all envs in one numpy call; a test checks the equivalence step by step.
"""

from __future__ import annotations

from typing import Any, Sequence

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from stable_baselines3.common.vec_env import VecEnv

from . import system
from .params import EnvParams, SystemParams


def _spaces(sys: SystemParams, env: EnvParams) -> tuple[gym.spaces.Box, gym.spaces.Box]:
    # A bound no state can pass within one episode: start within init_radius of a target in
    # the box, speed at most sqrt(2) u_max + max|f| (max|f| < 0.11, checked by a test).
    reach = sys.bound + env.init_radius + env.episode_steps * sys.dt * (np.sqrt(2) * sys.u_max
                                                                        + 0.11)
    lim = float(np.ceil(reach / sys.bound))
    obs = gym.spaces.Box(-lim, lim, shape=(2,), dtype=np.float32)
    act = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
    return obs, act


def control_from_action(a: np.ndarray, sys: SystemParams) -> np.ndarray:
    """Normalized action (batch, 2) in [-1, 1] -> saturated control u (batch, 2)."""
    return sys.u_max * np.clip(np.asarray(a, dtype=np.float64), -1.0, 1.0)


def reward(x: np.ndarray, u: np.ndarray, target: np.ndarray, env: EnvParams) -> np.ndarray:
    """Paper's per-step reward. x, u: (batch, 2) -> (batch,)."""
    e = x - target
    return -env.state_weight * (e * e).sum(-1) - env.control_weight * (u * u).sum(-1)


def _reset_state(rng: np.random.Generator, target: np.ndarray, env: EnvParams) -> np.ndarray:
    return system.sample_disc(rng, target, 0.0, env.init_radius, 1)[0]


class NodeEnv(gym.Env):
    """Stabilize ``target``: one plant, gymnasium API. The reference env for the benchmark."""

    metadata = {"render_modes": []}

    def __init__(self, target: Sequence[float], sys: SystemParams, env: EnvParams) -> None:
        self.target = np.asarray(target, dtype=np.float64)
        self.sys, self.cfg = sys, env
        self.observation_space, self.action_space = _spaces(sys, env)
        self.x = self.target.copy()
        self.t = 0

    def _obs(self) -> np.ndarray:
        return system.normalize(self.x, self.sys).astype(np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.x = _reset_state(self.np_random, self.target, self.cfg)
        self.t = 0
        return self._obs(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        u = control_from_action(np.asarray(action)[None], self.sys)
        r = float(reward(self.x[None], u, self.target, self.cfg)[0])
        self.x = system.step(self.x[None], u, self.sys)[0]
        self.t += 1
        return self._obs(), r, False, self.t >= self.cfg.episode_steps, {}


class NodeVecEnv(VecEnv):
    """n copies of :class:`NodeEnv` stepped in one vectorized call, with SB3 auto-reset."""

    def __init__(self, target: Sequence[float], sys: SystemParams, env: EnvParams,
                 n_envs: int) -> None:
        obs, act = _spaces(sys, env)
        self.render_mode = None
        super().__init__(n_envs, obs, act)
        self.target = np.asarray(target, dtype=np.float64)
        self.sys, self.cfg = sys, env
        self.x = np.repeat(self.target[None], n_envs, axis=0)
        self.t = np.zeros(n_envs, dtype=np.int64)
        self.rngs: list[np.random.Generator] = [seeding.np_random(None)[0]
                                                for _ in range(n_envs)]
        self._actions = np.zeros((n_envs, 2), dtype=np.float32)

    def _obs(self) -> np.ndarray:
        return system.normalize(self.x, self.sys).astype(np.float32)

    def reset(self) -> np.ndarray:
        for i in range(self.num_envs):
            if self._seeds[i] is not None:
                self.rngs[i] = seeding.np_random(self._seeds[i])[0]
            self.x[i] = _reset_state(self.rngs[i], self.target, self.cfg)
        self.t[:] = 0
        self._reset_seeds()
        self._reset_options()
        return self._obs()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        u = control_from_action(self._actions, self.sys)
        rew = reward(self.x, u, self.target, self.cfg).astype(np.float32)
        self.x = system.step(self.x, u, self.sys)
        self.t += 1
        dones = self.t >= self.cfg.episode_steps
        obs = self._obs()
        infos: list[dict[str, Any]] = [{"TimeLimit.truncated": bool(d)} for d in dones]
        for i in np.flatnonzero(dones):   # resets only: all envs share one episode length
            infos[i]["terminal_observation"] = obs[i].copy()
            self.x[i] = _reset_state(self.rngs[i], self.target, self.cfg)
            self.t[i] = 0
            obs[i] = self._obs()[i]
        return obs, rew, dones.copy(), infos

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(self, attr_name) for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *args: Any, indices: Any = None, **kw: Any
                   ) -> list[Any]:
        return [getattr(self, method_name)(*args, **kw) for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def _indices(self, indices: Any) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        return [indices] if isinstance(indices, int) else list(indices)
