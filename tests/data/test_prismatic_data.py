"""A family with a prismatic joint through the data and the learning: samples (NaN degrees, a travel-share
distinctness), graphs (the joint-type column, the fifth D-H column), references, the losses and targets that read
them, and the angle measures that do not wrap a travel. The SCARA of ``examples/scara``."""

import math
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch

from graphmatic_pl.data.features import chain_rows, graph_batch, node_feature_count
from graphmatic_pl.data.generate import GenerationSpec, distinct_degrees, generate_dataset
from graphmatic_pl.data.graphs import ManipulatorGraphs
from graphmatic_pl.errors import UserInputError
from graphmatic_pl.kinematics.dh import dh_frames
from graphmatic_pl.kinematics.pose import pose_from_matrix
from graphmatic_pl.kinematics.urdf import family_from_urdf
from graphmatic_pl.metrics.angles import angle_mse, angle_r2, wrapped_mean
from graphmatic_pl.models.losses import fk_loss
from graphmatic_pl.models.targets import ResidualTarget, SinCosTarget, sliding_nodes

SCARA = Path(__file__).parents[2] / "examples" / "scara" / "scara.urdf"
SETTINGS = {"connectivity": "neighbour", "edge_features": "pair", "orientation": "rpy"}


@pytest.fixture(scope="module")
def scara():
    return family_from_urdf(SCARA, "base_link", "tool0")


@pytest.fixture(scope="module")
def scara_data(scara, tmp_path_factory):
    root = tmp_path_factory.mktemp("scara")
    spec = GenerationSpec(scara, samples_per_config=60, configs=2, validation_samples=20, validation_configs=1, seed=3)
    return generate_dataset(spec, root, progress=False)


def _truth(scara, count=16, seed=0):
    from graphmatic_pl.ik.refine import JointLimits

    theta = JointLimits.of_family(scara).sample(count, torch.Generator().manual_seed(seed))
    return theta, pose_from_matrix(dh_frames(theta, scara.nominal_table())[:, -1])


def test_a_graph_of_a_slide_carries_its_joint_type(scara):
    theta, pose = _truth(scara)
    batch = graph_batch(scara.nominal_table(), pose, theta, length=scara, mode="rg", **SETTINGS)
    x = batch.x.reshape(16, 4, -1)
    assert x.shape[-1] == node_feature_count("rg", "rpy", slides=True) == node_feature_count("rg", "rpy") + 1
    # [x, y, z, roll, pitch, yaw, theta_off, slides, theta_ref]: the flag after theta_off, 1 on the quill only
    assert x[:, :, 7].tolist() == [[0.0, 0.0, 1.0, 0.0]] * 16
    assert torch.equal(x[:, :, -1], theta.float()) and torch.equal(batch.theta_ref, theta.float().reshape(-1))
    assert batch.dh.shape == (16, 4, 5) and chain_rows(batch.dh)["prismatic"].tolist() == [False, False, True, False]
    assert sliding_nodes(batch).reshape(16, 4)[:, 2].all()
    # a family of revolute joints keeps the paper's layout (no column, four D-H columns)
    revolute = graph_batch(scara.nominal_table().__class__(*(getattr(scara.nominal_table(), k) for k in
                                                             ("a", "d", "alpha", "theta_off"))),
                           pose, theta, length=["ad"] * 4, mode="rg", **SETTINGS)
    assert revolute.x.shape[-1] == node_feature_count("rg", "rpy") and revolute.dh.shape[-1] == 4


def test_the_pose_loss_slides_the_quill(scara):
    theta, pose = _truth(scara, seed=1)
    batch = graph_batch(scara.nominal_table(), pose, None, length=scara, mode="de", **SETTINGS)
    flat = theta.reshape(-1)
    assert fk_loss(flat, batch) < 1e-12  # float32 poses of the true joint values
    lifted = theta.clone()
    lifted[:, 2] += 0.05  # the quill 5 cm lower: the loss is the squared 5 cm (the rotation unchanged)
    assert fk_loss(lifted.reshape(-1), batch) == pytest.approx(0.05 ** 2, rel=1e-4)
    turned = batch.clone()
    turned.dh = batch.dh[:, :, :4]  # read as revolute, the true values are far from the pose
    assert fk_loss(flat, turned) > 1e-3


def test_a_slides_residual_is_not_wrapped_and_sincos_is_refused(scara):
    theta, pose = _truth(scara, seed=2)
    reference = theta.clone()
    reference[:, 1] -= 4.0  # the elbow 4 rad off: wrapped to 4 - 2 pi
    reference[:, 2] -= 4.0  # a travel 4 m off (no real quill has it; a rail may): kept as 4 m
    batch = graph_batch(scara.nominal_table(), pose, reference, length=scara, mode="rg", **SETTINGS)
    residual = ResidualTarget().encode(theta.float().reshape(-1), batch).reshape(16, 4)
    assert torch.allclose(residual[:, 2], torch.full((16,), 4.0), atol=1e-5)
    assert torch.allclose(residual[:, 1], torch.full((16,), 4.0 - 2 * math.pi), atol=1e-5)
    with pytest.raises(UserInputError, match="model.target 'sincos'.*prismatic"):
        SinCosTarget().encode(theta.float().reshape(-1), batch)


def test_the_wrapped_measure_takes_a_travel_as_a_number():
    pred = torch.tensor([[0.1, 6.2], [0.3, 0.2]], dtype=torch.float64)
    target = torch.tensor([[0.0, 0.1], [0.1, 6.1]], dtype=torch.float64)
    turn = torch.tensor([True, False])  # joint 1 turns, joint 2 slides
    # joint 1: 0.1, 0.2; joint 2 (not wrapped): 6.1, -5.9 -- by hand
    assert angle_mse(pred, target, wrapped=turn) == pytest.approx((0.01 + 0.04 + 6.1 ** 2 + 5.9 ** 2) / 4)
    assert angle_mse(pred, target, wrapped=True) < 0.1  # every column wrapped: the travel's 6.1 m lost
    assert wrapped_mean(target, turn)[1] == pytest.approx(3.1)  # the slide's arithmetic mean
    # R²: each group around its own best constant (joint 1 on the circle: 0.05; joint 2: 3.1)
    ss_res = 0.01 + 0.04 + 6.1 ** 2 + 5.9 ** 2
    ss_tot = 0.05 ** 2 * 2 + 3.0 ** 2 * 2
    assert angle_r2(pred, target, wrapped=turn) == pytest.approx(1 - ss_res / ss_tot)


def test_the_samples_of_a_scara(scara, scara_data):
    table = pq.read_table(next(Path(scara_data).glob("*.parquet")))
    assert np.isnan(table.column("theta_deg_3").to_numpy()).all()  # a travel has no degrees
    quill = table.column("theta_3").to_numpy()
    assert quill.min() >= 0 and quill.max() <= 0.18 and quill.std() > 0.02  # spread over the 18 cm
    assert np.isfinite(table.column("theta_deg_1").to_numpy()).all()
    # distinctness compares a travel by its share: 1 unit is travel / 360 (0.5 mm of the quill's 18 cm)
    assert distinct_degrees(scara, np.array([[0.0, 0.0, 0.18 / 360, 0.0]]))[0, 2] == pytest.approx(1.0)
    assert distinct_degrees(scara, np.array([[math.pi, 0, 0, 0]]))[0, 0] == pytest.approx(180.0)


def test_the_graphs_of_a_scara_dataset(scara_data):
    graphs = ManipulatorGraphs(scara_data, "train", mode="rg", ref_range_deg=10.0)
    batch = graphs.batch(torch.arange(len(graphs)))
    assert graphs.num_node_features == node_feature_count("rg", "rpy", slides=True)
    assert batch.dh.shape[-1] == 5 and graphs.chain_tables()["prismatic"].tolist() == [False, False, True, False]
    offset = (batch.theta_ref - batch.y).reshape(-1, 4).double()
    # the references: 10 degrees on a joint that turns, 10/360 of the travel (5 mm) on the quill
    assert offset[:, 0].abs().max() <= math.radians(10) + 1e-6 and offset[:, 0].abs().max() > math.radians(5)
    assert offset[:, 2].abs().max() <= 0.18 * 10 / 360 + 1e-6 and offset[:, 2].abs().max() > 0.18 * 5 / 360
    assert fk_loss(batch.y, batch) < 1e-10  # the stored poses are the stored joint values' on the slide's chain
