"""Graph features in memory: a hand-built 3-joint graph, pose layouts, link lengths, the model's fast path."""

import math

import numpy as np
import pytest
import torch

from graphmatic_pl._compat import DataBatch
from graphmatic_pl.data.features import (
    NO_CONFIG,
    edge_template,
    graph_batch,
    link_lengths,
    node_feature_count,
    stored_pose,
)
from graphmatic_pl.errors import UserInputError
from graphmatic_pl.kinematics import DHTable, load_family

H = math.pi / 2
R = math.sqrt(0.5)
#: A 3-joint arm shaped like dof3: U_1 = d_1 = 0.5 m, U_2 = a_2 = 0.3 m, U_3 = a_3 = 0.2 m.
DH = DHTable(a=np.array([0.0, 0.3, 0.2]), d=np.array([0.5, 0.0, 0.0]), alpha=np.array([H, 0.0, 0.0]),
             theta_off=np.array([0.0, H, 0.0]))
LENGTH = ["d", "a", "a"]
#: Two targets: yaw 90 degrees (quaternion (r, 0, 0, r)) and roll 90 degrees (quaternion (r, r, 0, 0)).
POSE6 = torch.tensor([[0.1, 0.2, 0.3, 0.0, 0.0, H], [-0.2, 0.0, 0.7, H, 0.0, 0.0]])
POSE10 = torch.tensor([[0.1, 0.2, 0.3, 0.0, 0.0, H, R, 0.0, 0.0, R], [-0.2, 0.0, 0.7, H, 0.0, 0.0, R, R, 0.0, 0.0]])
THETA_REF = torch.tensor([[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]])
SETTINGS = {"mode": "rg", "edge_features": "pair", "orientation": "rpy"}

#: ``pair`` features [alpha_i, U_i, alpha_j, U_j] of the edges i -> j, written out from DH.
PAIR = {(0, 1): [H, 0.5, 0, 0.3], (1, 0): [0, 0.3, H, 0.5], (0, 2): [H, 0.5, 0, 0.2], (2, 0): [0, 0.2, H, 0.5],
        (1, 2): [0, 0.3, 0, 0.2], (2, 1): [0, 0.2, 0, 0.3]}
EDGES = {"neighbour": [(0, 1), (1, 0), (1, 2), (2, 1)], "full": [(0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1)]}


def nodes(pose_part: list[list[float]]) -> torch.Tensor:
    """Node features of the two graphs, (6, F): the pose part of each graph, then theta_off_i, theta_ref_i."""
    offsets = [0.0, H, 0.0]
    return torch.tensor([[*pose_part[g], offsets[i], float(THETA_REF[g, i])] for g in range(2) for i in range(3)])


@pytest.mark.parametrize("connectivity", ["neighbour", "full"])
def test_hand_built_graphs_with_pair_edges(connectivity):
    batch = graph_batch(DH, POSE10, THETA_REF, length=LENGTH, connectivity=connectivity, **SETTINGS)
    assert type(batch) is DataBatch and batch.num_graphs == 2
    assert torch.equal(batch.x, nodes([[0.1, 0.2, 0.3, 0.0, 0.0, H], [-0.2, 0.0, 0.7, H, 0.0, 0.0]]))
    pairs = EDGES[connectivity]
    assert torch.equal(batch.edge_template, torch.tensor(pairs).t())
    assert batch.edge_index.tolist() == [[s + 3 * g for g in (0, 1) for s, _ in pairs],
                                         [r + 3 * g for g in (0, 1) for _, r in pairs]]
    assert torch.equal(batch.edge_attr, torch.tensor([PAIR[p] for _ in (0, 1) for p in pairs]))
    assert batch.batch.tolist() == [0, 0, 0, 1, 1, 1] and batch.ptr.tolist() == [0, 3, 6]
    assert torch.equal(batch.theta_ref, torch.tensor([0.1, 0.2, 0.3, 0.4, 0.5, 0.6]))
    assert torch.equal(batch.pose, POSE10)
    assert batch.sample.tolist() == [0, 1] and batch.config_id.tolist() == [NO_CONFIG] * 2
    assert batch.y is None and "y" not in batch  # no known angles: no target, so a loss on it fails


@pytest.mark.parametrize("orientation", ["quaternion", "matrix"])
def test_hand_built_singularity_free_orientations(orientation):
    batch = graph_batch(DH, POSE6, THETA_REF, length=LENGTH, connectivity="neighbour", mode="rg",
                        edge_features="pair", orientation=orientation)
    yaw90 = {"quaternion": [R, 0, 0, R], "matrix": [0, -1, 0, 1, 0, 0, 0, 0, 1]}[orientation]
    roll90 = {"quaternion": [R, R, 0, 0], "matrix": [1, 0, 0, 0, 0, -1, 0, 1, 0]}[orientation]
    expected = nodes([[0.1, 0.2, 0.3, *yaw90], [-0.2, 0.0, 0.7, *roll90]])
    assert batch.x.shape == (6, node_feature_count("rg", orientation))
    torch.testing.assert_close(batch.x, expected, rtol=0, atol=1e-7)


def test_de_mode_and_known_angles():
    theta = torch.tensor([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]], dtype=torch.float64)
    batch = graph_batch(DH, POSE10, length=LENGTH, mode="de", connectivity="neighbour", edge_features="sender",
                        orientation="rpy", theta=theta, config_id=torch.tensor([7, 8]), sample=torch.tensor([3, 9]))
    assert batch.x.shape == (6, 7) and "theta_ref" not in batch
    assert torch.equal(batch.x[:, -1], torch.tensor([0.0, H, 0.0] * 2))
    # sender: [alpha_i, U_i] of the edges (0,1), (1,0), (1,2), (2,1)
    assert torch.equal(batch.edge_attr[:4], torch.tensor([[H, 0.5], [0, 0.3], [0, 0.3], [0, 0.2]]))
    assert batch.y.dtype == torch.float32 and batch.y.tolist() == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    assert batch.config_id.tolist() == [7, 8] and batch.sample.tolist() == [3, 9]


def test_pose_layouts_give_the_stored_pose():
    # (B, 7): a quaternion with w < 0 and norm 2 is the same rotation as (r, 0, 0, r): yaw 90 degrees.
    pose7 = torch.tensor([[0.1, 0.2, 0.3, -2 * R, 0.0, 0.0, -2 * R], [-0.2, 0.0, 0.7, R, R, 0.0, 0.0]],
                         dtype=torch.float64)
    for pose in (POSE6.double(), pose7):
        torch.testing.assert_close(stored_pose(pose), POSE10.double(), rtol=0, atol=1e-7)
    assert stored_pose(POSE10) is POSE10
    with pytest.raises(ValueError, match=r"pose of shape \(2, 5\)"):
        stored_pose(POSE10[:, :5])


def test_shared_rows_equal_per_sample_rows():
    shared = graph_batch(DH, POSE10, THETA_REF, length=LENGTH, connectivity="full", **SETTINGS)
    rows = {k: torch.as_tensor(getattr(DH, k)).expand(2, 3) for k in ("a", "d", "alpha", "theta_off")}
    per_sample = graph_batch(rows, POSE10, THETA_REF, length=LENGTH, connectivity="full", **SETTINGS)
    assert sorted(shared.keys()) == sorted(per_sample.keys())
    for key in shared.keys():
        assert torch.equal(shared[key], per_sample[key]), key


@pytest.mark.parametrize("family", ["dof3", "dof5", "dof6"])
def test_link_lengths_invert_the_family_table(family):
    fam = load_family(family)
    lengths = np.stack([fam.sample_link_lengths(np.random.default_rng(seed)) for seed in range(4)])
    tables = [fam.dh_table(u) for u in lengths]
    a, d = (torch.tensor(np.stack([getattr(t, k) for t in tables])) for k in ("a", "d"))
    assert torch.equal(link_lengths(a, d, fam), torch.from_numpy(lengths))
    assert torch.equal(link_lengths(a, d, [j.length for j in fam.joints]), torch.from_numpy(lengths))


def test_batch_takes_the_models_fast_path(monkeypatch):
    from graphmatic_pl.models.module import GraphMaticModule

    torch.manual_seed(0)
    batch = graph_batch(DH, POSE10, THETA_REF, length=LENGTH, connectivity="full", **SETTINGS)
    module = GraphMaticModule(node_channels=8, edge_channels=4, message_precision="32")
    calls = []
    uniform = module.conv.forward_uniform
    monkeypatch.setattr(module.conv, "forward_uniform", lambda *args: calls.append(1) or uniform(*args))
    fast = module(batch)
    assert calls and fast.shape == (6,)
    del batch.edge_template  # PyG's propagate on the edge list
    torch.testing.assert_close(module(batch), fast, rtol=1e-5, atol=1e-6)
    assert len(calls) == 1


def test_bad_inputs_get_one_clear_sentence():
    common = {"length": LENGTH, "connectivity": "neighbour", "edge_features": "pair", "orientation": "rpy"}
    with pytest.raises(ValueError, match="theta_ref"):
        graph_batch(DH, POSE10, mode="rg", **common)
    with pytest.raises(ValueError, match="theta_ref"):
        graph_batch(DH, POSE10, THETA_REF, mode="de", **common)
    with pytest.raises(ValueError, match=r"theta_ref of shape \(2, 2\)"):
        graph_batch(DH, POSE10, THETA_REF[:, :2], mode="rg", **common)
    with pytest.raises(ValueError, match=r"dh.a of shape \(3, 3\)"):
        graph_batch({"a": torch.zeros(3, 3), "d": DH.d, "alpha": DH.alpha, "theta_off": DH.theta_off}, POSE10,
                    THETA_REF, mode="rg", **common)
    with pytest.raises(ValueError, match="length"):
        graph_batch(DH, POSE10, THETA_REF, mode="rg", **{**common, "length": ["d", "a"]})
    with pytest.raises(UserInputError, match="connectivity 'ring'"):
        graph_batch(DH, POSE10, THETA_REF, mode="rg", **{**common, "connectivity": "ring"})


def test_edge_template_is_shared_with_the_dataset():
    from graphmatic_pl.data import graphs

    assert graphs.edge_template is edge_template and graphs.graph_batch is graph_batch


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_batch_on_the_poses_device_equals_the_cpu_batch():
    cpu = graph_batch(DH, POSE6, THETA_REF, length=LENGTH, connectivity="full", mode="rg", edge_features="sender_hop",
                      orientation="matrix")
    gpu = graph_batch(DH, POSE6.cuda(), THETA_REF, length=LENGTH, connectivity="full", mode="rg",
                      edge_features="sender_hop", orientation="matrix")
    assert sorted(cpu.keys()) == sorted(gpu.keys())
    for key in cpu.keys():
        assert gpu[key].device.type == "cuda", key
        torch.testing.assert_close(gpu[key].cpu(), cpu[key], rtol=0, atol=1e-6, msg=key)


def test_a_cache_gives_the_same_batch_and_never_answers_for_another_arm():
    """LearnedIK's cache: the template, a shared arm's edge features and a size's topology kept between calls; the
    batch equal to one built without it, for a second call, another size, another arm and other settings."""
    other = DHTable(a=np.array([0.0, 0.35, 0.25]), d=np.array([0.45, 0.0, 0.0]), alpha=np.array([H, 0.0, H]),
                    theta_off=np.array([0.1, H, 0.0]))
    cache: dict = {}
    calls = [(DH, POSE10, THETA_REF, "full", "pair"), (DH, POSE10, THETA_REF, "full", "pair"),
             (DH, POSE10[:1], THETA_REF[:1], "full", "pair"), (other, POSE10, THETA_REF, "full", "pair"),
             (other, POSE10, THETA_REF, "neighbour", "pair"), (other, POSE10, THETA_REF, "neighbour", "sender_hop")]
    for dh, pose, ref, connectivity, edges in calls:
        settings = {"mode": "rg", "orientation": "rpy", "connectivity": connectivity, "edge_features": edges}
        fresh = graph_batch(dh, pose, ref, length=LENGTH, **settings)
        cached = graph_batch(dh, pose, ref, length=LENGTH, **settings, cache=cache)
        assert sorted(fresh.keys()) == sorted(cached.keys())
        for key in fresh.keys():
            assert torch.equal(fresh[key], cached[key]), key
    assert sum(k[0] == "arm" for k in cache) == 4 and sum(k[0] == "topology" for k in cache) == 3
    assert torch.equal(cached.edge_attr.reshape(2, -1, 3)[0], cached.edge_attr.reshape(2, -1, 3)[1])
