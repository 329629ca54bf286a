"""The recorder: phi_e's and phi_v's inputs and outputs, per edge and node type, named, from any batch."""

import math

import pytest
import torch

from graphmatic_pl.data.features import graph_batch
from graphmatic_pl.errors import UserInputError
from graphmatic_pl.kinematics import load_family
from graphmatic_pl.models.module import GraphMaticModule
from graphmatic_pl.symbolic import record, varying_columns

SETTINGS = {"mode": "rg", "connectivity": "neighbour", "edge_features": "pair", "orientation": "rpy",
            "feedback": False}


def _batch(size=16, seed=0, **settings):
    family = load_family("dof3")
    generator = torch.Generator().manual_seed(seed)
    table = family.dh_table(torch.tensor([0.5, 0.4, 0.3], dtype=torch.float64).numpy())
    pose = torch.rand(size, 10, generator=generator, dtype=torch.float64)
    pose[:, 6:] = pose[:, 6:] / pose[:, 6:].norm(dim=1, keepdim=True)
    pose = torch.cat([pose[:, :3], pose[:, 6:]], dim=1)  # (B, 7): position, quaternion
    reference = torch.rand(size, 3, generator=generator) * 2 * math.pi
    s = {**SETTINGS, **settings}
    return graph_batch(table, pose, reference if s["mode"] == "rg" else None, length=family, **s)


def _module(**kwargs):
    torch.manual_seed(0)
    return GraphMaticModule(node_channels=8 + 6 * kwargs.get("feedback", False), edge_channels=4, hidden_units=8,
                            message_precision="32", **kwargs).eval()


def test_recorded_outputs_are_the_layers_and_messages_are_pygs():
    module, batch = _module(), _batch()
    records = record(module, batch, SETTINGS)
    assert records.edge_inputs.shape == (16, 4, 2 * 8 + 4) and records.messages.shape == (16, 4, 6)
    assert records.node_inputs.shape == (16, 3, 8 + 6) and records.outputs.shape == (16, 3, 1)
    with torch.no_grad():
        layer = module.output(batch)  # the fast path, forward_uniform
        pyg = module.conv.edge_messages(batch.x, batch.edge_index, batch.edge_attr)  # PyG's message()
    torch.testing.assert_close(records.outputs.reshape(-1, 1), layer.double(), rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(records.messages.reshape(-1, 6), pyg.double(), rtol=1e-5, atol=1e-6)


def test_names_and_the_columns_a_formula_may_use():
    records = record(_module(), _batch(), SETTINGS)
    # edge 0 is joint 1 -> joint 2: [v_1, v_2, alpha1, U1, alpha2, U2]
    names = records.edge_names[0]
    assert names[:8] == ["x", "y", "z", "roll", "pitch", "yaw", "theta_off1", "theta_ref1"]
    assert names[8:16] == ["x", "y", "z", "roll", "pitch", "yaw", "theta_off2", "theta_ref2"]
    assert names[16:] == ["alpha1", "U1", "alpha2", "U2"]
    keep = varying_columns(records.edge_inputs[:, 0], names)
    # one D-H table: offsets, twists and lengths constant; the receiver's pose a repeat of the sender's
    assert [names[k] for k in keep] == ["x", "y", "z", "roll", "pitch", "yaw", "theta_ref1", "theta_ref2"]
    assert records.node_names[2] == ["x", "y", "z", "roll", "pitch", "yaw", "theta_off3", "theta_ref3",
                                     "m1", "m2", "m3", "m4", "m5", "m6"]


def test_link_lengths_vary_between_configurations():
    family = load_family("dof3")
    first, second = _batch(8, 0), _batch(8, 1)
    other = family.dh_table(torch.tensor([0.6, 0.3, 0.35], dtype=torch.float64).numpy())
    dh = {k: torch.stack([torch.as_tensor(getattr(t, k)) for t in
                          [family.dh_table(torch.tensor([0.5, 0.4, 0.3], dtype=torch.float64).numpy())] * 8
                          + [other] * 8]) for k in ("a", "d", "alpha", "theta_off")}
    pose = torch.cat([first.pose, second.pose])
    reference = torch.cat([first.theta_ref, second.theta_ref]).reshape(16, 3)
    batch = graph_batch(dh, pose, reference, length=family, **SETTINGS)
    records = record(_module(), batch, SETTINGS)
    names = records.edge_names[0]
    used = [names[k] for k in varying_columns(records.edge_inputs[:, 0], names)]
    assert "U1" in used and "U2" in used and "alpha1" not in used


def test_feedback_rounds_are_all_recorded():
    settings = {**SETTINGS, "feedback": True}
    module = _module(feedback=True, rounds=2, target="residual")
    records = record(module, _batch(feedback=True), settings)
    assert records.outputs.shape == (32, 3, 1)
    assert "fb_px" in records.node_names[0] and records.node_names[0][-7] == "theta_ref1"


def test_message_rounds_are_refused():
    module = GraphMaticModule(node_channels=8, edge_channels=4, hidden_units=8, message_rounds=2)
    with pytest.raises(UserInputError, match="message_rounds 2"):
        record(module, _batch(), SETTINGS)


def test_truths_are_the_true_angles_in_the_target_and_linear_messages_are_recorded():
    settings = {**SETTINGS, "mode": "de", "connectivity": "full"}
    family = load_family("dof3")
    table = family.dh_table(torch.tensor([0.5, 0.4, 0.3], dtype=torch.float64).numpy())
    generator = torch.Generator().manual_seed(3)
    theta = torch.rand(12, 3, generator=generator, dtype=torch.float64) * 2 - 1
    from graphmatic_pl.kinematics.jacobian import dh_pose

    position, rotation = dh_pose(theta, *(torch.as_tensor(getattr(table, k)).expand(12, 3)
                                          for k in ("a", "d", "alpha", "theta_off")))
    from graphmatic_pl.kinematics.pose import matrix_to_quat

    pose = torch.cat([position, matrix_to_quat(rotation)], dim=1)
    batch = graph_batch(table, pose, None, length=family, theta=theta, **settings)
    torch.manual_seed(0)
    module = GraphMaticModule(node_channels=7, edge_channels=4, hidden_units=8, message_size=2, target="sincos",
                              message_precision="32", message_lengths="linear", length_columns=[1, 3]).eval()
    records = record(module, batch, settings)
    torch.testing.assert_close(records.truths, torch.stack([theta.sin(), theta.cos()], dim=-1), rtol=0, atol=1e-7)
    with torch.no_grad():
        messages = module.conv.edge_messages(batch.x, batch.edge_index, batch.edge_attr)
    torch.testing.assert_close(records.messages.reshape(-1, 2), messages.double(), rtol=1e-5, atol=1e-6)
    # without true angles (a solver's query) the truths are unknown, not zero
    query = graph_batch(table, pose, None, length=family, **settings)
    assert bool(record(module, query, settings).truths.isnan().all())
