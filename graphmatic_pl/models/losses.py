"""The training objective's parts: the angle loss (the paper's MSE), the forward-kinematics loss (ours) and the
messages' L1 penalty (ours, for distillation), each a function of its own; :func:`objective` weighs them and
averages them over the feedback rounds.

A new loss is a function here and a weight (a ``model.*`` key) in the module.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch.nn.functional as F
from torch import Tensor
from torch_geometric.data import Batch

from graphmatic_pl.errors import UserInputError
from graphmatic_pl.models.targets import Target

__all__ = ["fk_loss", "angle_loss", "objective", "LOSS_WEIGHTS"]

#: The module's hyperparameters that weigh the parts of :func:`objective`, by part name.
LOSS_WEIGHTS = ("angle_loss", "pose_loss", "message_l1", "message_kl")


def batch_dh(batch: Batch, option: str) -> Tensor:
    """``batch.dh``, each graph's D-H rows (B, n, 4 or 5), or one line naming ``option``, the setting that needs
    them, where the batch has none."""
    dh = getattr(batch, "dh", None)
    if dh is None:
        raise UserInputError(f"{option} evaluates each graph's chain: its batches need the D-H rows (graphs of a "
                             "dataset or of graph_batch carry them)")
    return dh


def fk_loss(theta: Tensor, batch: Batch) -> Tensor:
    """The forward-kinematics loss of joint angles ``theta`` (total nodes,) on ``batch``'s graphs: the mean over
    graphs of ``|p - p_t|² + |R - R_t|_F² / 2`` (m² and rad²: ``|R - R_t|_F² = 4 (1 - cos angle)``, the squared
    geodesic angle to second order), ``p, R`` the pose of ``theta`` on each graph's own D-H chain (``batch.dh``),
    ``p_t, R_t`` its target (``batch.pose``, the rotation from the quaternion), computed in ``theta``'s dtype."""
    from graphmatic_pl.data.features import chain_rows
    from graphmatic_pl.kinematics.jacobian import dh_pose
    from graphmatic_pl.kinematics.pose import quat_to_matrix

    dh = batch_dh(batch, "model.pose_loss")
    size, n = dh.shape[:2]
    position, rotation = dh_pose(theta.reshape(size, n), **chain_rows(dh.to(theta.dtype)))
    target = quat_to_matrix(batch.pose[:, 6:10].to(theta.dtype))
    return ((position - batch.pose[:, :3].to(theta.dtype)).square().sum(-1)
            + 0.5 * (rotation - target).square().sum((-1, -2))).mean()


def angle_loss(output: Tensor, theta: Tensor, batch: Batch, encoding: Target) -> Tensor:
    """The paper's loss: the MSE of the layer's ``output`` (total nodes, channels) against the true angles
    ``theta`` (total nodes,) as ``encoding`` encodes them on ``batch`` (the round's graphs: a residual is against
    that round's theta_ref)."""
    return F.mse_loss(output, encoding.encode(theta, batch))


def objective(rounds: Sequence[tuple[Tensor, Tensor, Batch]], batch: Batch, weights: Mapping[str, float],
              encoding: Target, messages: Mapping[str, Tensor] | None = None) -> tuple[Tensor, dict[str, Tensor]]:
    """The training objective of a step and its parts.

    Every round's angles are scored, and each part is the mean over the rounds given: ``angle_loss`` times the
    MSE of each round's output, plus ``pose_loss`` times the forward-kinematics loss of each round's angles, plus
    ``message_l1`` times the mean absolute message and ``message_kl`` times the messages' KL divergence (of the last
    layer call, ``messages``).

    Args:
        rounds: per scored round, ``(output, theta, graphs)``: the layer's output (total nodes, channels), its
            decoded angles (total nodes,) and the graphs it was computed on.
        batch: the step's batch (its ``y`` the true angles).
        weights: the weight of each part of :data:`LOSS_WEIGHTS` (0: the part is not computed).
        encoding: the module's output encoding.
        messages: the message penalties of the last layer call, by weight name (``message_l1``: the mean absolute
            message; ``message_kl``: the KL divergence summed over the components); those absent are not computed.

    Returns:
        ``(total, parts)``: the weighted sum and each computed part unweighted.
    """
    parts = {}
    if weights.get("angle_loss"):
        parts["angle_loss"] = sum(angle_loss(out, batch.y, graphs, encoding) for out, _, graphs in rounds) / len(rounds)
    if weights.get("pose_loss"):
        parts["pose_loss"] = sum(fk_loss(theta, batch) for _, theta, _ in rounds) / len(rounds)
    for name, value in (messages or {}).items():
        if weights.get(name):
            parts[name] = value
    total = sum(weights[name] * value for name, value in parts.items())
    return total, parts
