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

__all__ = ["Target", "AngleTarget", "ResidualTarget", "SinCosTarget", "TARGETS", "output_encoding", "sliding_nodes"]


def _theta_ref(batch: Batch) -> Tensor:
    reference = getattr(batch, "theta_ref", None)
    if reference is None:
        raise UserInputError("model.target 'residual' refines theta_ref: it needs data.mode rg")
    return reference


def wrap(angle: Tensor) -> Tensor:
    """``angle`` wrapped into [-pi, pi)."""
    return torch.remainder(angle + math.pi, 2 * math.pi) - math.pi


def sliding_nodes(batch: Batch) -> Tensor | None:
    """(total nodes,) bool: the nodes whose joint slides (their target is a travel, metres, never wrapped), read off
    the joint types the batch's ``dh`` carries in a fifth column (:func:`graphmatic_pl.data.features.chain_rows`);
    ``None`` where every joint turns."""
    dh = getattr(batch, "dh", None)
    if dh is None or dh.shape[-1] < 5:
        return None
    return dh[:, :, 4].reshape(-1) != 0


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
    ``theta_ref + residual`` (a layer that outputs 0 predicts theta_ref). A sliding joint's residual is not wrapped
    (a travel, metres)."""

    def encode(self, theta: Tensor, batch: Batch) -> Tensor:
        residual = theta - _theta_ref(batch)
        slides = sliding_nodes(batch)
        return (wrap(residual) if slides is None else torch.where(slides, residual, wrap(residual)))[:, None]

    def decode(self, output: Tensor, batch: Batch) -> Tensor:
        return _theta_ref(batch) + output[:, 0]


class SinCosTarget(Target):
    """Ours: ``(sin theta, cos theta)``, two outputs per node with no jump at 0 / 2 pi; the angle is their
    ``atan2`` in [0, 2 pi) (the output's scale does not matter)."""

    channels = 2

    def encode(self, theta: Tensor, batch: Batch) -> Tensor:
        _refuse_slides(batch)
        return torch.stack([torch.sin(theta), torch.cos(theta)], dim=-1)

    def decode(self, output: Tensor, batch: Batch) -> Tensor:
        _refuse_slides(batch)
        return torch.remainder(torch.atan2(output[:, 0], output[:, 1]), 2 * math.pi)


def _refuse_slides(batch: Batch) -> None:
    if sliding_nodes(batch) is not None:
        raise UserInputError("model.target 'sincos' encodes angles on the circle, and this family has a prismatic "
                             "joint (a travel in metres); expected model.target angle or residual")


#: Values of ``model.target`` and their encodings.
TARGETS: dict[str, type[Target]] = {"angle": AngleTarget, "residual": ResidualTarget, "sincos": SinCosTarget}


def output_encoding(name: str) -> Target:
    """The encoding named ``name`` (a key of :data:`TARGETS`)."""
    if name not in TARGETS:
        raise UserInputError(f"model.target '{name}': expected one of {', '.join(TARGETS)}")
    return TARGETS[name]()
