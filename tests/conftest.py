"""Shared fixtures: the repo's params, tiny params, and analytic (untrained) nodes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from lyapgraph.node.synthesis import Node
from lyapgraph.core.params import load_params
from lyapgraph.node.ppo import TrainingCurve

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "tests" / "tiny_params.yaml"


@pytest.fixture(scope="session")
def params():
    return load_params(yaml.safe_load((ROOT / "params.yaml").read_text()))


@pytest.fixture(scope="session")
def tiny_dict():
    return yaml.safe_load(TINY.read_text())


@pytest.fixture(scope="session")
def tiny(tiny_dict):
    return load_params(tiny_dict)


SYSTEM = load_params(yaml.safe_load((ROOT / "params.yaml").read_text())).system


class LinearController:
    """u = -k (x - c) - f(x), saturated by the plant: an analytic stand-in for a PPO policy
    whose closed-loop equilibrium is exactly c."""

    def __init__(self, center, k=2.0):
        self.c, self.k = np.asarray(center, dtype=float), k

    def __call__(self, x):
        x = np.asarray(x)
        return -self.k * (x - self.c) - SYSTEM.drift(x)


class QuadraticV:
    """V(x) = |x - eq|^2 on torch batches (a module-level class, so nodes pickle)."""

    def __init__(self, eq):
        self.eq = np.asarray(eq, dtype=float)

    def __call__(self, x):
        return ((x - torch.as_tensor(self.eq, dtype=x.dtype)) ** 2).sum(-1)


def fake_node(center, radius=1.5, accepted=True, equilibrium=None):
    """A Node with an analytic controller and a quadratic V; no training."""
    c = np.asarray(center, dtype=float)
    eq = c if equilibrium is None else np.asarray(equilibrium, dtype=float)
    curve = TrainingCurve(np.array([0.0]), np.array([-1.0]), np.array([0.0]), np.array([-1.0]),
                          False)
    V = QuadraticV(eq)
    return Node(center=c, equilibrium=eq, radius=float(radius), level=float(radius) ** 2,
                sublevel_radius=float(radius), accepted=accepted, seed=0, rest_speed=0.0,
                curve=curve, lyapunov_loss=np.zeros(1), seconds={},
                controller=LinearController(eq), lyapunov=V)


@pytest.fixture
def make_node():
    return fake_node
