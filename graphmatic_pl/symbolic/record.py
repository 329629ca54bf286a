"""Inputs and outputs of a trained layer's phi_e and phi_v, per edge type and node type, with their names.

A graph has one topology for a whole family, so every edge has a *type*, its (sender, receiver) pair of joints,
and every node the joint it stands for. Within a type some inputs cannot vary (alpha and theta_off are fixed per
joint) and some are copies (every node carries the same pose, so an edge's sender and receiver repeat it): what
a distilled expression of that type may use is the rest (:func:`varying_columns`). :func:`record` evaluates the
layer's own MLPs on any ``Batch`` (a dataset's, or one built in memory by
:func:`graphmatic_pl.data.features.graph_batch` for D-H values no dataset holds).

Names: joints count from 1 as in the paper (``theta_ref2`` is joint 2's reference); the pose and the
reference's pose error are the same on every node and carry no number (``x``, ``roll``, ``qw``, ``fb_px``);
the aggregated message components are ``m1``, ``m2``, ...
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor
from torch_geometric.data import Batch

from graphmatic_pl.data.features import FEEDBACK_SIZE, next_round
from graphmatic_pl.errors import UserInputError
from graphmatic_pl.models.conv import GraphMaticConv
from graphmatic_pl.models.module import GraphMaticModule

__all__ = ["Records", "record", "node_feature_names", "edge_feature_names", "varying_columns"]

_ORIENTATION_NAMES = {"rpy": ["roll", "pitch", "yaw"], "quaternion": ["qw", "qx", "qy", "qz"],
                      "matrix": [f"r{i}{j}" for i in range(1, 4) for j in range(1, 4)]}
_FEEDBACK_NAMES = ["fb_px", "fb_py", "fb_pz", "fb_rx", "fb_ry", "fb_rz"]
assert len(_FEEDBACK_NAMES) == FEEDBACK_SIZE


def node_feature_names(joint: int, *, mode: str, orientation: str, feedback: bool) -> list[str]:
    """Names of the node features of joint ``joint`` (0-based) in the order of
    :func:`graphmatic_pl.data.features.node_features`."""
    k = joint + 1
    return ["x", "y", "z", *_ORIENTATION_NAMES[orientation], f"theta_off{k}",
            *(_FEEDBACK_NAMES if feedback else []), *([f"theta_ref{k}"] if mode == "rg" else [])]


def edge_feature_names(sender: int, receiver: int, edge_features: str) -> list[str]:
    """Names of the features of edge ``sender -> receiver`` (0-based joints) in the order of
    :func:`graphmatic_pl.data.features.edge_table`."""
    s, r = sender + 1, receiver + 1
    return {"pair": [f"alpha{s}", f"U{s}", f"alpha{r}", f"U{r}"], "receiver": [f"alpha{r}", f"U{r}"],
            "sender": [f"alpha{s}", f"U{s}"], "sender_hop": [f"alpha{s}", f"U{s}", "hop"]}[edge_features]


@dataclass
class Records:
    """What phi_e and phi_v saw and gave on G graphs (float64).

    Attributes:
        edge_inputs: (G, E, 2 F + F_e) phi_e's inputs ``[v_sender, v_receiver, e]``, edges in ``template``'s order.
        messages: (G, E, M) the messages (:meth:`GraphMaticConv.edge_model`).
        node_inputs: (G, n, F + M) phi_v's inputs ``[v, sum of the messages received]``.
        outputs: (G, n, out) phi_v's outputs (the layer's, in the model's ``target``).
        template: (2, E) sender and receiver of every edge of one graph.
        edge_names: per edge type, the name of each column of ``edge_inputs``.
        node_names: per node, the name of each column of ``node_inputs``.
        truths: (G, n, out) the graphs' true joint angles in the model's ``target`` (what phi_v is trained towards):
            ``distill --node-target truth`` fits phi_v to them; NaN where the batch carries no true angles
            (``graph_batch`` without ``theta``).
    """

    edge_inputs: Tensor
    messages: Tensor
    node_inputs: Tensor
    outputs: Tensor
    template: Tensor
    edge_names: list[list[str]]
    node_names: list[list[str]]
    truths: Tensor | None = None


def _check_distillable(module: GraphMaticModule) -> None:
    if module.hparams.message_rounds != 1:
        raise UserInputError(f"model.message_rounds {module.hparams.message_rounds}: distillation takes the "
                             "single layer of one message round (the paper's)")


def _one_layer(conv: GraphMaticConv, x: Tensor, edge_attr: Tensor, template: Tensor):
    """phi_e's and phi_v's inputs and outputs on dense graphs ``x`` (G, n, F), ``edge_attr`` (G, E, F_e)."""
    sender, receiver = template
    edge_inputs = torch.cat([x[:, sender], x[:, receiver], edge_attr], dim=-1)
    messages = conv.edge_model(edge_inputs)
    aggregated = messages.new_zeros(x.shape[0], x.shape[1], messages.shape[-1]).index_add_(1, receiver, messages)
    node_inputs = torch.cat([x, aggregated], dim=-1)
    return edge_inputs, messages, node_inputs, conv.phi_v(node_inputs)


@torch.no_grad()
def record(module: GraphMaticModule, batch: Batch, settings: dict) -> Records:
    """The inputs and outputs of ``module``'s phi_e and phi_v on ``batch`` (graphs of one topology), every
    feedback round's (the rounds share the layer).

    Args:
        module: a trained module of one message round.
        batch: graphs with ``edge_template`` (a dataset's batch or :func:`graph_batch`'s).
        settings: the data settings the graphs were built with: ``mode``, ``orientation``, ``feedback``,
            ``edge_features``.
    """
    _check_distillable(module)
    template = getattr(batch, "edge_template", None)
    if template is None:
        raise ValueError("record: the batch needs an edge_template (graphs of one topology)")
    module.eval()
    conv = module.conv
    size = batch.num_graphs
    n = batch.x.shape[0] // size
    parts = []
    for k in range(module.hparams.rounds):
        if k:  # the next feedback round starts from this round's angles
            batch = next_round(batch, module.decode(parts[-1][-1].reshape(size * n, -1), batch))
        x = batch.x.reshape(size, n, -1).float()
        edge_attr = batch.edge_attr.reshape(size, template.shape[1], -1).float()
        y = getattr(batch, "y", None)
        truth = (module.encoding.encode(y, batch).reshape(size, n, -1).float() if y is not None
                 else x.new_full((size, n, module.encoding.channels), math.nan))
        parts.append((*_one_layer(conv, x, edge_attr, template), truth))
    edge_inputs, messages, node_inputs, outputs, truths = (torch.cat(p).double() for p in zip(*parts))
    names = {k: settings[k] for k in ("mode", "orientation", "feedback")}
    messages_names = [f"m{c + 1}" for c in range(messages.shape[-1])]
    edge_names = [node_feature_names(s, **names) + node_feature_names(r, **names)
                  + edge_feature_names(s, r, settings["edge_features"]) for s, r in template.t().tolist()]
    node_names = [node_feature_names(j, **names) + messages_names for j in range(n)]
    return Records(edge_inputs, messages, node_inputs, outputs, template.cpu(), edge_names, node_names, truths)


def varying_columns(values: Tensor, names: list[str], tolerance: float = 1e-9) -> list[int]:
    """Columns of ``values`` (rows, columns) a distilled expression may use: not constant over the rows (within
    ``tolerance`` relative to the column's scale) and not a repeat of an earlier column's name (the pose on both
    ends of an edge)."""
    seen, keep = set(), []
    spread = values.amax(0) - values.amin(0)
    scale = values.abs().amax(0).clamp_min(1.0)
    for k, name in enumerate(names):
        if name in seen or spread[k] <= tolerance * scale[k]:
            continue
        seen.add(name)
        keep.append(k)
    return keep
