"""Our variants of the module beyond the paper's: the forward-kinematics loss and several rounds of message
passing, against independent computations (the 3-DOF arm's closed form, the layer applied by hand)."""

import math

import numpy as np
import pytest
import torch

from graphmatic_pl.data.features import graph_batch
from graphmatic_pl.data.graphs import ManipulatorGraphs
from graphmatic_pl.errors import UserInputError
from graphmatic_pl.kinematics import load_family, matrix_to_quat, matrix_to_rpy
from graphmatic_pl.models.losses import fk_loss
from graphmatic_pl.models.module import GraphMaticModule
from tests.closed_form import dof3_pose

SETTINGS = {"connectivity": "neighbour", "edge_features": "pair", "orientation": "rpy"}


def dof3_targets(count: int = 64, seed: int = 0):
    fam = load_family("dof3")
    table = fam.dh_table(fam.sample_link_lengths(np.random.default_rng(seed)))
    generator = torch.Generator().manual_seed(seed)
    theta = torch.rand(count, 3, dtype=torch.float64, generator=generator) * 2 * math.pi
    p, r = (torch.tensor(x) for x in dof3_pose(theta.numpy(), table.d[0], table.a[1], table.a[2]))
    pose = torch.cat([p, matrix_to_rpy(r), matrix_to_quat(r)], dim=1)
    dh = {k: torch.tensor(getattr(table, k)) for k in ("a", "d", "alpha", "theta_off")}
    return fam, table, theta, pose, dh


def test_fk_loss_is_the_closed_form_pose_error_of_the_angles():
    fam, table, theta, pose, dh = dof3_targets()
    batch = graph_batch(dh, pose, length=fam, mode="de", theta=theta, **SETTINGS)
    generator = torch.Generator().manual_seed(3)
    guess = theta + (torch.rand(theta.shape, dtype=torch.float64, generator=generator) - 0.5)
    p, r = (torch.tensor(x) for x in dof3_pose(theta.numpy(), table.d[0], table.a[1], table.a[2]))
    p_guess, r_guess = (torch.tensor(x) for x in dof3_pose(guess.numpy(), table.d[0], table.a[1], table.a[2]))
    expected = ((p_guess - p).square().sum(-1) + 0.5 * (r_guess - r).square().sum((-1, -2))).mean()
    # float32 poses in the batch: the targets are the stored float32 numbers
    torch.testing.assert_close(fk_loss(guess.reshape(-1), batch), expected, atol=2e-7, rtol=1e-5)
    assert fk_loss(theta.reshape(-1), batch) < 1e-12  # the true angles land on the target
    # and the rotation term is the squared geodesic angle for small errors: |R - R_t|_F² = 4 (1 - cos angle)
    small = theta.clone()
    small[:, 2] += 1e-3
    loss = fk_loss(small.reshape(-1), batch)
    p_small, r_small = (torch.tensor(x) for x in dof3_pose(small.numpy(), table.d[0], table.a[1], table.a[2]))
    angle = torch.arccos(((r_small.transpose(-1, -2) @ r).diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2)
    torch.testing.assert_close(loss, ((p_small - p).square().sum(-1) + angle.square()).mean(), rtol=1e-4, atol=1e-12)


def test_the_fk_loss_alone_trains_a_model_towards_the_poses():
    fam, _, theta, pose, dh = dof3_targets(256)
    batch = graph_batch(dh, pose, length=fam, mode="de", theta=theta, **SETTINGS)
    torch.manual_seed(0)
    module = GraphMaticModule(node_channels=batch.x.shape[-1], edge_channels=4, hidden_units=16, target="sincos",
                              angle_loss=0.0, pose_loss=1.0, message_precision="32")
    optimizer = torch.optim.Adam(module.parameters(), lr=0.01)
    losses = []
    for _ in range(60):
        optimizer.zero_grad()
        loss, _, _ = module.objective(batch)
        loss.backward()
        optimizer.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < 0.5 * losses[0]


def test_fk_loss_has_finite_gradients_at_zero_error_and_weighs_its_parts():
    fam, _, theta, pose, dh = dof3_targets(32)
    batch = graph_batch(dh, pose, length=fam, mode="de", theta=theta, **SETTINGS)
    exact = theta.reshape(-1).clone().requires_grad_(True)
    fk_loss(exact, batch).backward()
    assert torch.isfinite(exact.grad).all() and exact.grad.abs().max() < 1e-6
    torch.manual_seed(0)
    module = GraphMaticModule(node_channels=batch.x.shape[-1], edge_channels=4, hidden_units=8, target="sincos",
                              angle_loss=0.0, pose_loss=1.0, message_precision="32")
    loss, parts, pred = module.objective(batch)
    assert set(parts) == {"pose_loss"}
    torch.testing.assert_close(loss, fk_loss(pred, batch))
    both = GraphMaticModule(node_channels=batch.x.shape[-1], edge_channels=4, hidden_units=8, angle_loss=0.5,
                            pose_loss=2.0, message_precision="32")
    loss, parts, pred = both.objective(batch)
    torch.testing.assert_close(loss, 0.5 * torch.nn.functional.mse_loss(pred, batch.y)
                               + 2.0 * fk_loss(pred, batch))


def test_loss_weights_are_checked():
    with pytest.raises(UserInputError, match="not both 0"):
        GraphMaticModule(angle_loss=0.0, pose_loss=0.0)
    with pytest.raises(UserInputError, match="expected weights >= 0"):
        GraphMaticModule(pose_loss=-1.0)
    with pytest.raises(UserInputError, match="model.message_rounds 0"):
        GraphMaticModule(message_rounds=0)


@pytest.mark.parametrize("shared", [True, False])
def test_message_rounds_equal_the_layers_applied_by_hand(family_datasets, shared):
    graphs = ManipulatorGraphs(family_datasets["dof6"], "train", mode="rg")
    batch = graphs.batch(torch.arange(0, 40, 3))
    torch.manual_seed(0)
    module = GraphMaticModule(node_channels=graphs.num_node_features, edge_channels=4, hidden_units=8,
                              message_rounds=3, share_rounds=shared, state_channels=5, message_precision="32").eval()
    layers = [module.conv] * 3 if shared else [module.conv, *module.round_convs]
    assert len(module.round_convs) == (0 if shared else 2)
    assert module.conv.node_channels == graphs.num_node_features + 5 and module.conv.out_channels == 1 + 5
    with torch.no_grad():
        state = torch.zeros(batch.x.shape[0], 5)
        for conv in layers:  # PyG's propagate on the edge list, not the module's fast path
            out = conv(torch.cat([batch.x, state], dim=-1), batch.edge_index, batch.edge_attr)
            state = out[:, 1:]
        torch.testing.assert_close(module(batch), out[:, 0], atol=1e-5, rtol=0)


def test_a_node_hears_of_joints_as_far_as_its_rounds_reach(family_datasets):
    """On the neighbour chain, joint 0's output depends on joint 3's reference only from three rounds on."""
    graphs = ManipulatorGraphs(family_datasets["dof6"], "train", mode="rg")
    batch = graphs.batch(torch.arange(8))
    batch.x, batch.edge_attr = batch.x.double(), batch.edge_attr.double()
    moved = batch.clone()
    moved.x = moved.x.clone().reshape(8, 6, -1)
    moved.x[:, 3, -1] += 3.0
    moved.x = moved.x.reshape(48, -1)
    changes = {}
    for rounds in (1, 2, 3):
        torch.manual_seed(0)
        module = GraphMaticModule(node_channels=graphs.num_node_features, edge_channels=4, hidden_units=32,
                                  message_rounds=rounds, message_precision="32").double().eval()
        with torch.no_grad():
            changes[rounds] = (module(batch) - module(moved)).reshape(8, 6)[:, 0].abs().max().item()
    # no path: bit for bit the same; a path: the state's signal, small at initialisation but far above rounding
    assert changes[1] == 0 and changes[2] == 0 and changes[3] > 1e-12


def test_the_message_l1_penalty_is_the_mean_absolute_message_on_both_paths():
    fam, _, theta, pose, dh = dof3_targets(32)
    batch = graph_batch(dh, pose, torch.full_like(theta, 0.1), length=fam, mode="rg", theta=theta, **SETTINGS)
    torch.manual_seed(0)
    module = GraphMaticModule(node_channels=8, edge_channels=4, hidden_units=16, message_precision="32",
                              message_l1=0.5)
    # the fast path (edge_template), then PyG's propagate, then the fast path on other graphs: each step's penalty
    # is its own batch's, computed after it (a step that read the last call's messages would train on the batch
    # before, and backward through a freed graph: a second step of `fit` raised)
    moved = batch.clone()
    moved.x = moved.x + 0.25
    for graphs in (batch, batch.clone(), moved):
        if graphs is not batch and graphs is not moved:
            del graphs.edge_template
        total, parts, _ = module.objective(graphs)
        with torch.no_grad():
            by_hand = module.conv.edge_messages(graphs.x, graphs.edge_index, graphs.edge_attr).abs().mean()
            mse = torch.nn.functional.mse_loss(module.output(graphs), graphs.y[:, None])
        torch.testing.assert_close(parts["message_l1"], by_hand, rtol=1e-5, atol=1e-7)
        torch.testing.assert_close(total, mse + 0.5 * by_hand, rtol=1e-5, atol=1e-7)
        module.zero_grad()
        total.backward()
        assert module.conv.phi_e.lins[0].weight.grad.abs().sum() > 0
    with pytest.raises(UserInputError, match="model.message_l1 -1"):
        GraphMaticModule(message_l1=-1)


def test_the_kl_bottleneck_samples_in_training_and_is_the_gaussian_kl_on_both_paths():
    """`model.message_kl`: the penalty is 0.5 (mean mu^2 + sigma^2 - log sigma^2 - 1) summed over the components,
    mu phi_e's output, computed by hand from `edge_messages` on both paths; evaluation sees mu (the layer's output
    as without the bottleneck), training mu plus noise of the learned spread (measured over many edges); the
    gradient reaches the log-variance."""
    fam, _, theta, pose, dh = dof3_targets(512)
    batch = graph_batch(dh, pose, torch.full_like(theta, 0.1), length=fam, mode="rg", theta=theta, **SETTINGS)
    torch.manual_seed(0)
    module = GraphMaticModule(node_channels=8, edge_channels=4, hidden_units=16, message_precision="32",
                              message_kl=0.25)
    plain = GraphMaticModule(node_channels=8, edge_channels=4, hidden_units=16, message_precision="32")
    plain.load_state_dict({k: v for k, v in module.state_dict().items() if "message_log_var" not in k})
    log_var = torch.tensor([math.log(4.0), 0.0, math.log(0.25), 0.5, -1.0, 1.0])
    with torch.no_grad():
        module.conv.message_log_var.copy_(log_var)
        mu = module.conv.edge_messages(batch.x, batch.edge_index, batch.edge_attr)
    by_hand = 0.5 * (mu.square().mean(0) + log_var.exp() - log_var - 1.0)
    module.eval()
    plain.eval()
    for graphs in (batch, batch.clone()):  # the fast path (edge_template), then PyG's propagate
        if graphs is not batch:
            del graphs.edge_template
        with torch.no_grad():
            torch.testing.assert_close(module(graphs), plain(graphs), rtol=0, atol=0)
            _, parts, _ = module.objective(graphs)
        torch.testing.assert_close(parts["message_kl"], by_hand.sum(), rtol=1e-5, atol=1e-7)
    module.train()
    x_j = batch.x.index_select(0, batch.edge_index[0])
    x_i = batch.x.index_select(0, batch.edge_index[1])
    with torch.no_grad():
        noise = module.conv.message(x_i, x_j, batch.edge_attr) - mu
    torch.testing.assert_close(noise.std(0), (0.5 * log_var).exp(), rtol=0.08, atol=0)
    total, parts, _ = module.objective(batch)
    total.backward()
    assert module.conv.message_log_var.grad.abs().min() > 0
    with pytest.raises(UserInputError, match="model.message_kl -1"):
        GraphMaticModule(message_kl=-1)
    with pytest.raises(UserInputError, match="the bottleneck's penalty is the last layer call's"):
        GraphMaticModule(message_kl=0.1, message_rounds=2)
