"""The 'stabilize node x*' task as a gymnasium env and as a vectorized SB3 VecEnv.

Both step the physics through the system's :meth:`~lyapgraph.systems.System.step`. The state
is n-dimensional and the control m-dimensional (m may be less than n). The action is the
normalized control a in [-1, 1]^m (SB3 recommends a symmetric unit box); the plant receives
u = u_bound * clip(a) (:meth:`~lyapgraph.systems.System.control`), which is exactly the paper's
saturation |u_i| <= u_max. The observation is the system's normalisation of the state (the
state box mapped to [-1, 1]^n); it is not clipped, since a state may wander outside the box
during training. The reward is the paper's R = -w_x e^T e - w_u u^T u with e = x - x* in raw
units, evaluated at the state the action is applied in. An episode starts uniformly in the
ball of ``init_radius`` about the target (:func:`reset_state`, which every PPO path uses).

:class:`NodeVecEnv` gives the same transitions as ``DummyVecEnv([NodeEnv] * n)`` for the same
seeds (env i seeded with seed + i, auto-reset with ``terminal_observation`` and
``TimeLimit.truncated``), but steps all envs in one numpy call; a test checks the equivalence
step by step.
"""

from __future__ import annotations

from typing import Any, Sequence

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from stable_baselines3.common.vec_env import VecEnv

from ..core.params import EnvParams
from ..systems import System, sample_shell


def _spaces(system: System, env: EnvParams) -> tuple[gym.spaces.Box, gym.spaces.Box]:
    # A bound no observation can pass within one episode: start within init_radius of a
    # target in the box, then at most the system's top speed (unbounded without one).
    if system.max_speed is None:
        lim = float("inf")
    else:
        reach = system.scale + env.init_radius + env.episode_steps * system.dt * system.max_speed
        lim = float(np.ceil(reach / system.scale))
    obs = gym.spaces.Box(-lim, lim, shape=(system.state_dim,), dtype=np.float32)
    act = gym.spaces.Box(-1.0, 1.0, shape=(system.control_dim,), dtype=np.float32)
    return obs, act


def reward(x: np.ndarray, u: np.ndarray, target: np.ndarray, env: EnvParams) -> np.ndarray:
    """Paper's per-step reward. x: (batch, n), u: (batch, m) -> (batch,)."""
    e = x - target
    return -env.state_weight * (e * e).sum(-1) - env.control_weight * (u * u).sum(-1)


def reset_state(rng: np.random.Generator, target: np.ndarray, env: EnvParams) -> np.ndarray:
    """An episode's first state: uniform in the ball of init_radius about the target."""
    return sample_shell(rng, target, 0.0, env.init_radius, 1, "area", len(target))[0]


class NodeEnv(gym.Env):
    """Stabilize ``target``: one plant, gymnasium API. The reference env for the benchmark."""

    metadata = {"render_modes": []}

    def __init__(self, target: Sequence[float], system: System, env: EnvParams) -> None:
        self.target = np.asarray(target, dtype=np.float64)
        self.system, self.cfg = system, env
        self.observation_space, self.action_space = _spaces(system, env)
        self.x = self.target.copy()
        self.t = 0

    def _obs(self) -> np.ndarray:
        return self.system.normalize(self.x).astype(np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.x = reset_state(self.np_random, self.target, self.cfg)
        self.t = 0
        return self._obs(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        u = self.system.control(np.asarray(action)[None])
        r = float(reward(self.x[None], u, self.target, self.cfg)[0])
        self.x = self.system.step(self.x[None], u)[0]
        self.t += 1
        return self._obs(), r, False, self.t >= self.cfg.episode_steps, {}


class NodeVecEnv(VecEnv):
    """n copies of :class:`NodeEnv` stepped in one vectorized call, with SB3 auto-reset."""

    def __init__(self, target: Sequence[float], system: System, env: EnvParams,
                 n_envs: int) -> None:
        obs, act = _spaces(system, env)
        self.render_mode = None
        super().__init__(n_envs, obs, act)
        self.target = np.asarray(target, dtype=np.float64)
        self.system, self.cfg = system, env
        self.x = np.repeat(self.target[None], n_envs, axis=0)
        self.t = np.zeros(n_envs, dtype=np.int64)
        self.rngs: list[np.random.Generator] = [seeding.np_random(None)[0]
                                                for _ in range(n_envs)]
        self._actions = np.zeros((n_envs, system.control_dim), dtype=np.float32)

    def _obs(self) -> np.ndarray:
        return self.system.normalize(self.x).astype(np.float32)

    def reset(self) -> np.ndarray:
        for i in range(self.num_envs):
            if self._seeds[i] is not None:
                self.rngs[i] = seeding.np_random(self._seeds[i])[0]
            self.x[i] = reset_state(self.rngs[i], self.target, self.cfg)
        self.t[:] = 0
        self._reset_seeds()
        self._reset_options()
        return self._obs()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        u = self.system.control(self._actions)
        rew = reward(self.x, u, self.target, self.cfg).astype(np.float32)
        self.x = self.system.step(self.x, u)
        self.t += 1
        dones = self.t >= self.cfg.episode_steps
        obs = self._obs()
        infos: list[dict[str, Any]] = [{"TimeLimit.truncated": bool(d)} for d in dones]
        for i in np.flatnonzero(dones):   # resets only: all envs share one episode length
            infos[i]["terminal_observation"] = obs[i].copy()
            self.x[i] = reset_state(self.rngs[i], self.target, self.cfg)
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
