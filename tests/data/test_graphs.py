"""Manipulator graphs: features and edges worked out from the stored samples, fast batch == PyG collate."""

import math

import numpy as np
import pandas as pd
import pytest
import torch
from torch_geometric.data import Batch

from graphmatic_pl.data.generate import GenerationSpec, generate_dataset
from graphmatic_pl.data.graphs import ManipulatorGraphs, edge_template, fast_loader
from graphmatic_pl.data.storage import read_manifest
from graphmatic_pl.kinematics import load_family


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    spec = GenerationSpec(load_family("dof3"), samples_per_config=200, configs=3, validation_samples=60,
                          validation_configs=2, seed=5)
    return generate_dataset(spec, tmp_path_factory.mktemp("graphs"), progress=False)


def test_edge_templates_by_hand():
    assert edge_template(3, "neighbour").tolist() == [[0, 1, 1, 2], [1, 0, 2, 1]]
    assert edge_template(3, "full").tolist() == [[0, 0, 1, 1, 2, 2], [1, 2, 0, 2, 0, 1]]
    assert edge_template(6, "full").shape == (2, 30)
    with pytest.raises(ValueError):
        edge_template(3, "ring")


@pytest.mark.parametrize("connectivity", ["neighbour", "full"])
def test_graph_of_a_sample_from_its_parquet_row(folder, connectivity):
    graphs = ManipulatorGraphs(folder, "train", mode="rg", connectivity=connectivity)
    manifest = read_manifest(folder)
    train = sorted((c for c in manifest["configurations"] if c["role"] == "train"), key=lambda c: c["config_id"])
    conf = train[1]
    row = pd.read_parquet(folder / conf["file"]).iloc[7]
    data = graphs[200 + 7]  # second training configuration, eighth sample
    assert int(data.config_id) == conf["config_id"]
    pose = [row[c] for c in ("x", "y", "z", "roll", "pitch", "yaw")]
    for i in range(3):
        expected = pose + [row[f"theta_off_{i + 1}"]]
        np.testing.assert_allclose(data.x[i, :7].numpy(), expected, rtol=1e-6, atol=1e-6)
        assert abs(data.x[i, 7].item() - row[f"theta_{i + 1}"]) <= math.radians(10) + 1e-6
        assert data.y[i].item() == pytest.approx(row[f"theta_{i + 1}"], abs=1e-6)
    # Edge i -> j carries the sender's twist alpha_i and link length U_i.
    for (sender, _receiver), attr in zip(data.edge_index.t().tolist(), data.edge_attr.tolist()):
        assert attr[0] == pytest.approx(row[f"alpha_{sender + 1}"], abs=1e-6)
        assert attr[1] == pytest.approx(conf["link_lengths"][sender], abs=1e-6)
    assert data.edge_index.shape[1] == (4 if connectivity == "neighbour" else 6)


def test_references_are_within_ten_degrees_and_seeded(folder):
    one = ManipulatorGraphs(folder, "train", mode="rg", ref_seed=0)
    again = ManipulatorGraphs(folder, "train", mode="rg", ref_seed=0)
    other = ManipulatorGraphs(folder, "train", mode="rg", ref_seed=1)
    delta = torch.rad2deg(one.store["theta_ref"] - one.store["theta"])
    assert delta.abs().max() <= 10.0 + 1e-4 and delta.abs().max() > 9.0
    assert abs(delta.mean()) < 1.0  # uniform in [-10, 10]
    assert torch.equal(one.store["theta_ref"], again.store["theta_ref"])
    assert not torch.equal(one.store["theta_ref"], other.store["theta_ref"])


def test_de_mode_has_no_reference(folder):
    graphs = ManipulatorGraphs(folder, "train", mode="de")
    assert graphs.num_node_features == 7 and graphs[0].x.shape == (3, 7)
    assert "theta_ref" not in graphs.store


def test_processed_names_encode_every_setting(folder):
    names = {ManipulatorGraphs(folder, split, mode=mode, connectivity=conn, ref_seed=seed).processed_file_names[0]
             for split in ("train", "validation") for mode in ("de", "rg") for conn in ("neighbour", "full")
             for seed in (0, 1)}
    assert len(names) == 2 * 2 * 2 * 2 - 4  # the seed of the references does not change DE data


def test_cache_is_reused(folder):
    first = ManipulatorGraphs(folder, "validation", mode="rg")
    path = first.processed_paths[0]
    stamp = __import__("os").stat(path).st_mtime_ns
    ManipulatorGraphs(folder, "validation", mode="rg")
    assert __import__("os").stat(path).st_mtime_ns == stamp


@pytest.mark.parametrize("mode", ["de", "rg"])
@pytest.mark.parametrize("connectivity", ["neighbour", "full"])
def test_fast_batch_equals_pyg_collate(folder, mode, connectivity):
    graphs = ManipulatorGraphs(folder, "train", mode=mode, connectivity=connectivity)
    index = torch.tensor([17, 3, 399, 250, 3])
    fast = graphs.batch(index)
    reference = Batch.from_data_list([graphs[int(i)] for i in index])
    assert fast.num_graphs == reference.num_graphs == 5
    for key in ("x", "edge_index", "edge_attr", "y", "batch", "ptr", "config_id", "pose", "sample"):
        assert torch.equal(fast[key], reference[key]), key


def test_loader_covers_the_split_and_reshuffles(folder):
    graphs = ManipulatorGraphs(folder, "train")
    indices = torch.arange(100, 400)
    loader = fast_loader(graphs, indices, batch_size=64, shuffle=True, seed=3)
    epochs = [torch.cat([b.sample for b in loader]) for _ in range(2)]
    for order in epochs:
        assert sorted(order.tolist()) == indices.tolist()
    assert not torch.equal(epochs[0], epochs[1])
    again = [torch.cat([b.sample for b in fast_loader(graphs, indices, batch_size=64, shuffle=True, seed=3)])]
    assert torch.equal(again[0], epochs[0])


@pytest.mark.parametrize("shuffle", [False, True])
def test_loader_under_lightnings_distributed_sampler(folder, shuffle):
    from lightning.fabric.utilities.distributed import DistributedSamplerWrapper

    graphs = ManipulatorGraphs(folder, "train")
    loader = fast_loader(graphs, torch.arange(301), batch_size=50, shuffle=shuffle, seed=2)
    seen = []
    for rank in range(2):  # what Lightning does to a custom sampler under DDP, one rank at a time
        twin = fast_loader(graphs, torch.arange(301), batch_size=50, shuffle=shuffle, seed=2)
        sampler = DistributedSamplerWrapper(twin.sampler, num_replicas=2, rank=rank, shuffle=False)
        rank_loader = torch.utils.data.DataLoader(twin.dataset, batch_size=None, sampler=sampler,
                                                  collate_fn=twin.collate_fn)
        seen.append([b.sample for b in rank_loader])
    assert len(seen[0]) == len(seen[1]) == 4  # 7 batches, padded to 4 per rank with one repeated batch
    everything = torch.cat([torch.cat(s) for s in seen])
    assert set(everything.tolist()) == set(range(301))
    assert len(loader) == 7


def test_bad_split_and_missing_dataset(tmp_path, folder):
    from graphmatic_pl.errors import UserInputError

    with pytest.raises(UserInputError, match="split 'test'"):
        ManipulatorGraphs(folder, "test")
    with pytest.raises(UserInputError, match="no manifest.json"):
        ManipulatorGraphs(tmp_path, "train")
