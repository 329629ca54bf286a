"""``feedback``: the pose error of theta_ref on every node, against the 3-DOF arm's closed form, in the dataset's
batches and in the in-memory ones."""

import math

import numpy as np
import pytest
import torch

from graphmatic_pl.data.datamodule import GraphMaticDataModule
from graphmatic_pl.data.features import FEEDBACK_SIZE, graph_batch, node_feature_count, reference_feedback
from graphmatic_pl.data.graphs import ManipulatorGraphs
from graphmatic_pl.errors import UserInputError
from graphmatic_pl.kinematics import load_family, matrix_to_quat, matrix_to_rpy
from tests.closed_form import dof3_pose, rodrigues, rotation_angle_deg


def test_feedback_is_the_pose_error_of_theta_ref_in_closed_form():
    fam = load_family("dof3")
    table = fam.dh_table(fam.sample_link_lengths(np.random.default_rng(0)))
    generator = torch.Generator().manual_seed(1)
    theta = torch.rand(200, 3, dtype=torch.float64, generator=generator) * 2 * math.pi
    theta_ref = theta + (torch.rand(200, 3, dtype=torch.float64, generator=generator) * 2 - 1) * math.radians(10)
    p, r = (torch.tensor(x) for x in dof3_pose(theta.numpy(), table.d[0], table.a[1], table.a[2]))
    p_ref, r_ref = (torch.tensor(x) for x in dof3_pose(theta_ref.numpy(), table.d[0], table.a[1], table.a[2]))
    pose = torch.cat([p, matrix_to_rpy(r), matrix_to_quat(r)], dim=1)
    dh = {k: torch.tensor(getattr(table, k)) for k in ("a", "d", "alpha", "theta_off")}
    error = reference_feedback(theta_ref, dh, pose)
    assert error.shape == (200, FEEDBACK_SIZE) and error.dtype == torch.float64
    torch.testing.assert_close(error[:, :3], p - p_ref, atol=1e-12, rtol=0)
    # the rotation part turns the reference's orientation into the target's, by the geodesic angle
    torch.testing.assert_close(rodrigues(error[:, 3:]) @ r_ref, r, atol=1e-9, rtol=0)
    np.testing.assert_allclose(error[:, 3:].norm(dim=-1).numpy(), np.radians(rotation_angle_deg(r_ref.numpy(),
                                                                                                  r.numpy())),
                               atol=1e-6)


def test_dataset_batches_carry_it_before_theta_ref_as_the_in_memory_ones_do(family_datasets):
    graphs = ManipulatorGraphs(family_datasets["dof6"], "train", mode="rg", feedback=True)
    plain = ManipulatorGraphs(family_datasets["dof6"], "train", mode="rg")
    assert graphs.num_node_features == node_feature_count("rg", "rpy", True) == plain.num_node_features + 6
    index = torch.arange(0, len(graphs), 7)
    batch, reference = graphs.batch(index), plain.batch(index)
    x, x_plain = batch.x.reshape(len(index), 6, -1), reference.x.reshape(len(index), 6, -1)
    torch.testing.assert_close(x[..., :7], x_plain[..., :7], rtol=0, atol=0)  # pose, theta_off as before
    assert torch.equal(batch.theta_ref, reference.theta_ref) and torch.equal(x[..., -1].reshape(-1), batch.theta_ref)
    assert (x[:, :1, 7:13] == x[:, :, 7:13]).all()  # the same on every node
    tables = graphs.chain_tables()
    rows = {k: tables[k][graphs.store["config_row"][index]] for k in ("a", "d", "alpha", "theta_off")}
    in_memory = graph_batch(rows, graphs.store["pose"][index], graphs.store["theta_ref"][index], length=load_family(
        "dof6"), mode="rg", connectivity="neighbour", edge_features="pair", orientation="rpy", feedback=True)
    torch.testing.assert_close(in_memory.x, batch.x, atol=1e-6, rtol=0)
    # theta_ref's pose error, nonzero: the references are off by up to 10 degrees a joint
    assert x[:, 0, 7:10].norm(dim=-1).min() > 0


def test_feedback_needs_rg_and_sets_the_models_input_size(family_datasets, tmp_path):
    with pytest.raises(UserInputError, match="needs a reference: data.mode rg"):
        ManipulatorGraphs(family_datasets["dof3"], "train", mode="de", feedback=True)
    data = GraphMaticDataModule(family="dof3", root=str(tmp_path), mode="rg", feedback=True)
    assert data.num_node_features == 8 + FEEDBACK_SIZE
