"""``model.target``: the angle (the paper's), the wrapped residual against theta_ref, and (sin, cos); what the
layer outputs, what the loss compares, and that predictions are angles whatever the target."""

import math

import pytest
import torch
from torch_geometric.data import Batch

from graphmatic_pl.errors import UserInputError
from graphmatic_pl.models.module import GraphMaticModule


def batch_of(theta: torch.Tensor, theta_ref: torch.Tensor | None) -> Batch:
    return Batch(y=theta, theta_ref=theta_ref) if theta_ref is not None else Batch(y=theta)


def test_residual_target_is_the_wrapped_difference_and_decodes_to_theta():
    module = GraphMaticModule(target="residual")
    theta = torch.tensor([0.1, 6.2, 3.0, 0.0, 2 * math.pi - 1e-3])
    theta_ref = torch.tensor([6.25, 0.05, 3.1, -0.15, 0.01])  # theta + U(-10, 10) deg, not wrapped, as stored
    batch = batch_of(theta, theta_ref)
    encoded = module.encode(theta, batch)
    expected = torch.tensor([0.1 - 6.25 + 2 * math.pi, 6.2 - 0.05 - 2 * math.pi, -0.1, 0.15,
                             -1e-3 - 0.01])
    torch.testing.assert_close(encoded[:, 0], expected, atol=1e-6, rtol=0)
    assert encoded.shape == (5, 1) and (encoded.abs() < math.pi).all()
    decoded = module.decode(encoded, batch)
    # theta_ref + residual is theta up to a turn; a turn changes no pose
    turns = (decoded - theta) / (2 * math.pi)
    torch.testing.assert_close(turns, turns.round(), atol=1e-6, rtol=0)
    # a layer that outputs nothing predicts theta_ref: the baseline
    torch.testing.assert_close(module.decode(torch.zeros(5, 1), batch), theta_ref)


def test_sincos_target_round_trips_into_zero_to_two_pi():
    module = GraphMaticModule(target="sincos")
    assert module.conv.phi_v.lins[-1].out_channels == 2
    theta = torch.linspace(0, 2 * math.pi, 50)[:-1]
    batch = batch_of(theta, None)
    encoded = module.encode(theta, batch)
    torch.testing.assert_close(encoded, torch.stack([theta.sin(), theta.cos()], -1))
    decoded = module.decode(encoded, batch)
    assert ((decoded >= 0) & (decoded < 2 * math.pi)).all()
    torch.testing.assert_close(decoded, theta, atol=1e-5, rtol=0)
    # scale does not matter: atan2 of a direction
    torch.testing.assert_close(module.decode(3 * encoded, batch), decoded, atol=1e-5, rtol=0)


def test_angle_target_is_the_papers():
    module = GraphMaticModule()
    theta = torch.tensor([0.5, 7.0])
    batch = batch_of(theta, None)
    assert torch.equal(module.encode(theta, batch), theta[:, None])
    assert torch.equal(module.decode(theta[:, None], batch), theta)


def test_residual_needs_theta_ref_and_unknown_targets_are_refused():
    with pytest.raises(UserInputError, match="needs data.mode rg"):
        GraphMaticModule(target="residual").encode(torch.zeros(3), batch_of(torch.zeros(3), None))
    with pytest.raises(UserInputError, match="model.target 'quaternion': expected one of angle, residual, sincos"):
        GraphMaticModule(target="quaternion")


def test_k_rounds_equal_k_single_rounds_applied_in_turn(family_datasets):
    """Rounds against graphs rebuilt from scratch by graph_batch with the last round's angles as theta_ref."""
    from graphmatic_pl.data.features import graph_batch
    from graphmatic_pl.data.graphs import ManipulatorGraphs
    from graphmatic_pl.kinematics import load_family

    graphs = ManipulatorGraphs(family_datasets["dof6"], "train", mode="rg", feedback=True)
    index = torch.arange(0, len(graphs), 5)
    torch.manual_seed(0)
    three = GraphMaticModule(node_channels=graphs.num_node_features, edge_channels=4, hidden_units=8,
                             target="residual", rounds=3, feedback=True, message_precision="32").eval()
    one = GraphMaticModule(node_channels=graphs.num_node_features, edge_channels=4, hidden_units=8,
                           target="residual", rounds=1, feedback=True, message_precision="32").eval()
    one.load_state_dict(three.state_dict())
    tables = graphs.chain_tables()
    rows = {k: tables[k][graphs.store["config_row"][index]] for k in ("a", "d", "alpha", "theta_off")}
    pose = graphs.store["pose"][index]
    with torch.no_grad():
        theta = one(graphs.batch(index))
        for _ in range(2):
            rebuilt = graph_batch(rows, pose, theta.reshape(len(index), 6), length=load_family("dof6"), mode="rg",
                                  connectivity="neighbour", edge_features="pair", orientation="rpy", feedback=True)
            theta = one(rebuilt)
        torch.testing.assert_close(three(graphs.batch(index)), theta, atol=1e-5, rtol=0)
        # and a round changes the prediction: it is not the first round repeated
        assert (three(graphs.batch(index)) - one(graphs.batch(index))).abs().max() > 1e-4


def test_rounds_need_feedback_graphs_and_at_least_one_round():
    with pytest.raises(UserInputError, match="needs graphs with feedback"):
        GraphMaticModule(rounds=2)
    with pytest.raises(UserInputError, match="model.rounds 0: expected >= 1"):
        GraphMaticModule(rounds=0)


def test_only_the_last_round_is_differentiated_and_its_gradients_are_those_of_all_rounds_recorded(family_datasets):
    from graphmatic_pl.data.features import next_round
    from graphmatic_pl.data.graphs import ManipulatorGraphs

    graphs = ManipulatorGraphs(family_datasets["dof6"], "train", mode="rg", feedback=True)
    batch = graphs.batch(torch.arange(0, len(graphs), 4))
    torch.manual_seed(0)
    module = GraphMaticModule(node_channels=graphs.num_node_features, edge_channels=4, hidden_units=8,
                              target="residual", rounds=3, feedback=True, message_precision="32")
    output, last = module.rounds_output(batch)
    grads = torch.autograd.grad(output.square().sum(), list(module.conv.parameters()))
    recorded, current = module.output(batch), batch  # every round with its autograd graph
    for _ in range(2):
        current = next_round(current, module.decode(recorded, current))
        recorded = module.output(current)
    torch.testing.assert_close(output, recorded, rtol=0, atol=0)
    for got, expected in zip(grads, torch.autograd.grad(recorded.square().sum(), list(module.conv.parameters()))):
        torch.testing.assert_close(got, expected, rtol=0, atol=0)
