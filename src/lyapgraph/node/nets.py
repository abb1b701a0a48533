"""The networks' shared building blocks: MLP construction and the torch and numpy forwards.

Both the PPO paths (the policy mean network, FusedPPO's numpy rollout) and the Lyapunov net
are plain MLPs of ``nn.Linear`` and activation modules. They are built by :func:`make_mlp`
and evaluated by :func:`mlp_forward` (torch, the modules' own kernels called as functions) or
:func:`numpy_mlp` (float32 numpy on views of the same parameters).
"""

from __future__ import annotations

import functools
from typing import Any, Callable, Sequence

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

ACTIVATIONS: dict[str, type[nn.Module]] = {"leaky_relu": nn.LeakyReLU, "relu": nn.ReLU,
                                           "tanh": nn.Tanh}

Layers = list[tuple[torch.Tensor, torch.Tensor, Any]]
"""[(W, b, activation or None)] of an MLP, in order"""


def make_mlp(n_in: int, hidden: Sequence[int], n_out: int, activation: type[nn.Module],
             out_activation: type[nn.Module] | None = None) -> nn.Sequential:
    """n_in - hidden... - n_out, ``activation`` after every hidden layer and
    ``out_activation`` (if any) after the last. Layers are created in order, so a seed gives
    the same weights as any other construction of the same layers."""
    layers: list[nn.Module] = []
    width = n_in
    for h in hidden:
        layers += [nn.Linear(width, h), activation()]
        width = h
    layers.append(nn.Linear(width, n_out))
    if out_activation is not None:
        layers.append(out_activation())
    return nn.Sequential(*layers)


def make_actor(n_in: int, arch: Sequence[int], activation: str, n_out: int) -> nn.Sequential:
    """The policy mean network n-arch-m (state in, action out), laid out as SB3's
    MlpExtractor + action_net."""
    return make_mlp(n_in, arch, n_out, ACTIVATIONS[activation])


def activation_fn(module: nn.Module) -> Callable[[torch.Tensor], torch.Tensor]:
    """The functional form of an activation module (the same kernel, no Module call)."""
    if isinstance(module, nn.LeakyReLU):
        return functools.partial(F.leaky_relu, negative_slope=module.negative_slope)
    if isinstance(module, nn.ReLU):
        return F.relu
    if isinstance(module, nn.Tanh):
        return torch.tanh
    if isinstance(module, nn.GELU):
        return functools.partial(F.gelu, approximate=module.approximate)
    raise ValueError(f"no functional form for {type(module).__name__}")


def linear_layers(seq: nn.Sequential) -> Layers:
    """[(W, b, activation or None)] of an MLP of Linear and activation modules."""
    mods = list(seq)
    return [(m.weight, m.bias, activation_fn(mods[i + 1]) if i + 1 < len(mods) else None)
            for i, m in enumerate(mods) if isinstance(m, nn.Linear)]


def mlp_forward(x: torch.Tensor, layers: Layers) -> torch.Tensor:
    """``seq(x)`` for a 2-D batch, bit for bit: ``F.linear`` is ``addmm(b, x, W.t())`` there."""
    for W, b, act in layers:
        x = torch.addmm(b, x, W.t())
        if act is not None:
            x = act(x)
    return x


def stack_layers(mlps: Sequence[Layers]) -> Layers | None:
    """Several MLPs of one shape and activations as one stack for :func:`stacked_forward`:
    [(W' (C, in, out), b (C, 1, out), activation)], or None where their shapes or activations
    differ."""
    first = mlps[0]
    if any(len(m) != len(first) or any(
            W.shape != W0.shape or b.shape != b0.shape or not _same_activation(a, a0)
            for (W, b, a), (W0, b0, a0) in zip(m, first)) for m in mlps):
        return None
    return [(torch.stack([m[j][0].detach().t() for m in mlps]),
             torch.stack([m[j][1].detach() for m in mlps])[:, None, :], first[j][2])
            for j in range(len(first))]


def _same_activation(a: Any, b: Any) -> bool:
    if isinstance(a, functools.partial) and isinstance(b, functools.partial):
        return a.func is b.func and a.keywords == b.keywords
    return a is b


def stacked_forward(x: torch.Tensor, layers: Layers) -> torch.Tensor:
    """C MLPs on C batches at once: (C, batch, in) -> (C, batch, out), member c by MLP c
    (:func:`stack_layers`), one batched matmul a layer; a member's rows are
    :func:`mlp_forward`'s up to the kernels' rounding (equal on the machines we checked)."""
    for Wt, b, act in layers:
        x = torch.baddbmm(b, x, Wt)
        if act is not None:
            x = act(x)
    return x


def numpy_activation(fn: Any) -> Callable[[np.ndarray], np.ndarray]:
    """The numpy form of one of :func:`activation_fn`'s activations (float32 stays float32)."""
    if isinstance(fn, functools.partial) and fn.func is F.leaky_relu:
        slope = np.float32(fn.keywords["negative_slope"])
        if not 0 <= slope <= 1:
            raise ValueError(f"leaky_relu slope {slope} outside [0, 1]")
        return lambda h: np.maximum(h, slope * h)      # = leaky_relu for 0 <= slope <= 1
    if fn is F.relu:
        return lambda h: np.maximum(h, np.float32(0))
    if fn is torch.tanh:
        return np.tanh
    raise ValueError(f"no numpy form for {fn}")


def numpy_layers(layers: Layers) -> list[tuple[np.ndarray, np.ndarray, Any]]:
    """:func:`linear_layers` as numpy views (W.T, b, activation) of the same parameters:
    in-place updates of the tensors show through (a copy or unpickled model needs new
    views)."""
    return [(W.detach().numpy().T, b.detach().numpy(),
             numpy_activation(act) if act is not None else None) for W, b, act in layers]


def numpy_mlp(x: np.ndarray, layers: list[tuple[np.ndarray, np.ndarray, Any]]) -> np.ndarray:
    """:func:`mlp_forward` in float32 numpy: the same function, numpy's rounding."""
    for Wt, b, act in layers:
        x = x @ Wt + b
        if act is not None:
            x = act(x)
    return x
