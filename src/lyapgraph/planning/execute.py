"""Closed-loop execution with switching: the system driven from funnel to funnel.

The active node's deterministic policy runs on the true system
(:meth:`lyapgraph.systems.System.step`); when |x - x_eq| < switch_tol for the active node
(paper: 0.01), the next node on the path takes over. The switch is measured from the node's
closed-loop equilibrium, which the policy really converges to. States are (n,), controls (m,).
A re-aimed node (``node.equilibrium.aim_*``) rests within aim_tol of its center;
the last hop then ends within switch_tol of the requested goal itself.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..core.params import ExecutionParams, Obstacle
from ..node.synthesis import Node
from ..systems import System, obstacle_distance


@dataclass(frozen=True)
class Trajectory:
    """A closed-loop run. t: (T,) s; x: (T, n); u: (T, m) applied at x[k] (last row 0);
    active: (T,) id of the node in control at each sample."""

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    active: np.ndarray
    path: tuple[int, ...]
    reached: bool        # every hop converged, the last within switch_tol of the goal (of the
                         # goal node's x_eq when that rests farther than switch_tol from it)
    collided: bool       # some sample lies inside an obstacle
    goal_error: float    # |x_final - goal| in raw units (goal = nominal goal point)


def simulate(path: Sequence[int], nodes: Sequence[Node], start: Sequence[float],
             goal: Sequence[float], system: System, cfg: ExecutionParams,
             obstacles: Sequence[Obstacle] = ()) -> Trajectory:
    """Run the switching controller along ``path`` (node ids into ``nodes``) from ``start``."""
    x = np.asarray(start, dtype=np.float64)[None].copy()
    xs, us, act = [x[0].copy()], [], []
    reached = True
    g = np.asarray(goal, dtype=np.float64)
    for hop, k in enumerate(path):
        node = nodes[k]
        # the last hop ends at the requested goal where its node rests within switch_tol of
        # it (a re-aimed goal node, lyapgraph.node.synthesis.aim_policy), else at the node's
        # rest point
        target = node.equilibrium
        if hop == len(path) - 1 and np.linalg.norm(node.equilibrium - g) < cfg.switch_tol:
            target = g
        for _ in range(cfg.max_steps_per_node):
            if np.linalg.norm(x[0] - target) < cfg.switch_tol:
                break
            u = node.controller(x)
            x = system.step(x, u)
            us.append(u[0])
            act.append(k)
            xs.append(x[0].copy())
        else:
            reached = False
            break
    X = np.array(xs)
    m = system.control_dim
    U = np.vstack(us + [np.zeros(m)]) if us else np.zeros((1, m))
    A = np.array(act + [act[-1] if act else (path[0] if path else -1)])
    collided = bool(obstacles) and bool(np.any(
        obstacle_distance(system.project(X), obstacles) < 0))
    return Trajectory(t=np.arange(len(X)) * system.dt, x=X, u=U, active=A,
                      path=tuple(int(p) for p in path), reached=reached, collided=collided,
                      goal_error=float(np.linalg.norm(X[-1] - g)))


def reached_many(path: Sequence[int], nodes: Sequence[Node], starts: np.ndarray,
                 goal: Sequence[float], system: System, cfg: ExecutionParams,
                 obstacles: Sequence[Obstacle] = ()) -> np.ndarray:
    """:func:`simulate` for many starts along one ``path`` at once, as a mask (N,): which
    runs reach the goal by the same switching rule and per-hop step budget, without
    entering an obstacle or leaving the box (the share of the box a controller brings home,
    as the published basins of attraction count it).

    Every run steps in lockstep; a run's hop advances as soon as it is within switch_tol of
    its hop's target (several hops at once if it already lies in the next ones' balls), and
    a run fails once its hop has taken ``max_steps_per_node`` steps."""
    x = np.array(starts, dtype=np.float64, copy=True)
    n_runs = len(x)
    if not path:
        return np.zeros(n_runs, dtype=bool)
    g = np.asarray(goal, dtype=np.float64)
    targets = [nodes[k].equilibrium for k in path]
    if np.linalg.norm(nodes[path[-1]].equilibrium - g) < cfg.switch_tol:
        targets[-1] = g
    hop = np.zeros(n_runs, dtype=int)
    steps = np.zeros(n_runs, dtype=int)
    done = np.zeros(n_runs, dtype=bool)
    alive = system.in_box(x) & (obstacle_distance(system.project(x), obstacles) >= 0)
    T = np.asarray(targets)
    while True:
        live = alive & ~done
        while live.any():       # switch every run already in its hop's ball
            arrive = live & (np.linalg.norm(x - T[np.minimum(hop, len(T) - 1)], axis=1)
                             < cfg.switch_tol)
            if not arrive.any():
                break
            last = arrive & (hop == len(T) - 1)
            done |= last
            hop[arrive & ~last] += 1
            steps[arrive & ~last] = 0
            live = alive & ~done
        if not live.any():
            break
        over = live & (steps >= cfg.max_steps_per_node)
        alive &= ~over
        live &= ~over
        for h in np.unique(hop[live]):
            idx = np.flatnonzero(live & (hop == h))
            x[idx] = system.step(x[idx], nodes[path[h]].controller(x[idx]))
        steps[live] += 1
        alive &= ~live | (system.in_box(x) & (obstacle_distance(system.project(x), obstacles)
                                             >= 0))
    return done & alive
