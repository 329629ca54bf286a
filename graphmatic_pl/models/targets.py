"""What the layer outputs per joint (``model.target``), and how that output becomes an angle.

Each target is one small class: the number of outputs per node, ``encode`` (the joint angles as the loss compares
them) and ``decode`` (the layer's output as joint angles). A new output encoding is a new class registered in
:data:`TARGETS`; the module only looks its name up.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor
from torch_geometric.data import Batch

from graphmatic_pl.errors import UserInputError

__all__ = ["Target", "AngleTarget", "ResidualTarget", "SinCosTarget", "TARGETS", "output_encoding"]


def _theta_ref(batch: Batch) -> Tensor:
    reference = getattr(batch, "theta_ref", None)
    if reference is None:
        raise UserInputError("model.target 'residual' refines theta_ref: it needs data.mode rg")
    return reference


def wrap(angle: Tensor) -> Tensor:
    """``angle`` wrapped into [-pi, pi)."""
    return torch.remainder(angle + math.pi, 2 * math.pi) - math.pi


class Target:
    """An output encoding of the joint angles.

    Attributes:
        channels: outputs per node.
    """

    channels = 1

    def encode(self, theta: Tensor, batch: Batch) -> Tensor:
        """What the layer is trained to output for joint angles ``theta`` (total nodes,): (total nodes, channels)."""
        raise NotImplementedError

    def decode(self, output: Tensor, batch: Batch) -> Tensor:
        """Joint angles (total nodes,), radians, from the layer's output (total nodes, channels)."""
        raise NotImplementedError


class AngleTarget(Target):
    """The paper's: the layer outputs theta itself."""

    def encode(self, theta: Tensor, batch: Batch) -> Tensor:
        return theta[:, None]

    def decode(self, output: Tensor, batch: Batch) -> Tensor:
        return output[:, 0]


class ResidualTarget(Target):
    """Ours, RG only: the wrapped residual ``wrap(theta - theta_ref)`` in [-pi, pi); the angle is
    ``theta_ref + residual`` (a layer that outputs 0 predicts theta_ref)."""

    def encode(self, theta: Tensor, batch: Batch) -> Tensor:
        return wrap(theta - _theta_ref(batch))[:, None]

    def decode(self, output: Tensor, batch: Batch) -> Tensor:
        return _theta_ref(batch) + output[:, 0]


class SinCosTarget(Target):
    """Ours: ``(sin theta, cos theta)``, two outputs per node with no jump at 0 / 2 pi; the angle is their
    ``atan2`` in [0, 2 pi) (the output's scale does not matter)."""

    channels = 2

    def encode(self, theta: Tensor, batch: Batch) -> Tensor:
        return torch.stack([torch.sin(theta), torch.cos(theta)], dim=-1)

    def decode(self, output: Tensor, batch: Batch) -> Tensor:
        return torch.remainder(torch.atan2(output[:, 0], output[:, 1]), 2 * math.pi)


#: Values of ``model.target`` and their encodings.
TARGETS: dict[str, type[Target]] = {"angle": AngleTarget, "residual": ResidualTarget, "sincos": SinCosTarget}


def output_encoding(name: str) -> Target:
    """The encoding named ``name`` (a key of :data:`TARGETS`)."""
    if name not in TARGETS:
        raise UserInputError(f"model.target '{name}': expected one of {', '.join(TARGETS)}")
    return TARGETS[name]()
