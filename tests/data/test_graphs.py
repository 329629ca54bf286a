"""Manipulator graphs: features and edges worked out from the stored samples, fast batch == PyG collate."""


import numpy as np
import pandas as pd
import pytest
import torch
from torch_geometric.data import Batch, Data

from graphmatic_pl._compat import DataBatch
from graphmatic_pl.data.features import DH_FIELDS, graph_batch, link_lengths
from graphmatic_pl.data.generate import GenerationSpec, generate_dataset
from graphmatic_pl.data.graphs import ManipulatorGraphs, edge_template, fast_loader
from graphmatic_pl.data.storage import POSE_COLUMNS, read_manifest
from graphmatic_pl.kinematics import DHTable, Family, load_family


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    spec = GenerationSpec(load_family("dof3"), samples_per_config=200, configs=3, validation_samples=60,
                          validation_configs=2, seed=5)
    return generate_dataset(spec, tmp_path_factory.mktemp("graphs"), progress=False)


def train_rows(folder) -> tuple[list[dict], pd.DataFrame]:
    """The train configurations of the manifest (by id) and their Parquet rows, in the dataset's sample order."""
    manifest = read_manifest(folder)
    train = sorted((c for c in manifest["configurations"] if c["role"] == "train"), key=lambda c: c["config_id"])
    return train, pd.concat([pd.read_parquet(folder / c["file"]) for c in train], ignore_index=True)


def test_edge_templates_by_hand():
    assert edge_template(3, "neighbour").tolist() == [[0, 1, 1, 2], [1, 0, 2, 1]]
    assert edge_template(3, "full").tolist() == [[0, 0, 1, 1, 2, 2], [1, 2, 0, 2, 0, 1]]
    assert edge_template(6, "full").shape == (2, 30)
    with pytest.raises(ValueError):
        edge_template(3, "ring")


def expected_edges(row: pd.Series, design: str, connectivity: str) -> tuple[list[list[int]], list[list[float]]]:
    """Edges and edge features of a dof3 graph, written out from a Parquet row (U = d_1, a_2, a_3)."""
    pairs = [(0, 1), (1, 0), (1, 2), (2, 1)] if connectivity == "neighbour" else \
        [(0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1)]
    alpha = [row["alpha_1"], row["alpha_2"], row["alpha_3"]]
    length = [row["d_1"], row["a_2"], row["a_3"]]
    features = []
    for s, r in pairs:
        features.append({"sender": [alpha[s], length[s]], "receiver": [alpha[r], length[r]],
                         "pair": [alpha[s], length[s], alpha[r], length[r]],
                         "sender_hop": [alpha[s], length[s], r - s]}[design])
    return [list(p) for p in zip(*pairs)], features


def data_from_row(row: pd.Series, design: str, connectivity: str, theta_ref: torch.Tensor | None, sample: int) -> Data:
    """A graph built by hand from a Parquet row, without the package's graph code."""
    pose = [row[c] for c in ("x", "y", "z", "roll", "pitch", "yaw")]
    x = [pose + [row[f"theta_off_{i}"]] for i in (1, 2, 3)]
    if theta_ref is not None:
        x = [node + [float(theta_ref[i])] for i, node in enumerate(x)]
    edge_index, edge_attr = expected_edges(row, design, connectivity)
    pose10 = [row[c] for c in ("x", "y", "z", "roll", "pitch", "yaw", "qw", "qx", "qy", "qz")]
    return Data(x=torch.tensor(x, dtype=torch.float32), edge_index=torch.tensor(edge_index),
                edge_attr=torch.tensor(edge_attr, dtype=torch.float32),
                y=torch.tensor([row[f"theta_{i}"] for i in (1, 2, 3)], dtype=torch.float32),
                theta_ref=None if theta_ref is None else theta_ref.clone(),
                config_id=torch.tensor([int(row["config_id"])]), pose=torch.tensor([pose10], dtype=torch.float32),
                sample=torch.tensor([sample]),
                dh=torch.tensor([[[row[f"{k}_{i}"] for k in ("a", "d", "alpha", "theta_off")] for i in (1, 2, 3)]],
                                dtype=torch.float64))


@pytest.mark.parametrize("mode", ["de", "rg"])
@pytest.mark.parametrize("connectivity", ["neighbour", "full"])
@pytest.mark.parametrize("design", ["pair", "receiver", "sender", "sender_hop"])
def test_fast_batch_equals_graphs_built_from_parquet_rows(folder, mode, connectivity, design):
    graphs = ManipulatorGraphs(folder, "train", mode=mode, connectivity=connectivity, edge_features=design)
    _, rows = train_rows(folder)
    index = torch.tensor([17, 3, 399, 250, 3, 207])
    refs = graphs.store.get("theta_ref")
    expected = Batch.from_data_list([data_from_row(rows.iloc[int(i)], design, connectivity,
                                                   None if refs is None else refs[int(i)], int(i)) for i in index])
    fast = graphs.batch(index)
    assert type(fast) is DataBatch and fast.num_graphs == 6 and graphs.num_edge_features == len(expected.edge_attr[0])
    assert sorted(fast.keys()) == sorted([*expected.keys(), "edge_template"])
    for key in ("x", "edge_index", "edge_attr", "y", "batch", "ptr", "config_id", "sample"):
        torch.testing.assert_close(fast[key], expected[key], rtol=0, atol=1e-6, msg=key)
    torch.testing.assert_close(fast.dh, expected.dh, rtol=0, atol=1e-12)  # each graph's own chain
    torch.testing.assert_close(fast.pose, expected.pose, rtol=0, atol=1e-6)
    if mode == "rg":  # the references are the model's input, drawn at processing: theta + U(-10, 10) degrees
        assert torch.equal(fast.theta_ref, fast.x[:, 7])  # their own attribute, and still the last node feature
        delta = torch.rad2deg(fast.theta_ref - fast.y)
        assert delta.abs().max() <= 10.0 + 1e-3
    else:
        assert "theta_ref" not in fast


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
    assert sorted(fast.keys()) == sorted([*reference.keys(), "edge_template"])
    for key in reference.keys():
        assert torch.equal(fast[key], reference[key]), key


def assert_same_batch(mem: Batch, fast: Batch) -> None:
    """Every attribute of two batches equal, bit for bit, with the same dtype."""
    assert type(mem) is type(fast) is DataBatch and mem.num_graphs == fast.num_graphs
    assert sorted(mem.keys()) == sorted(fast.keys())
    for key in fast.keys():
        assert mem[key].dtype == fast[key].dtype and torch.equal(mem[key], fast[key]), key


@pytest.mark.parametrize("mode", ["de", "rg"])
@pytest.mark.parametrize("connectivity", ["neighbour", "full"])
@pytest.mark.parametrize(("design", "orientation"), [("pair", "rpy"), ("receiver", "quaternion"), ("sender", "matrix"),
                                                     ("sender_hop", "rpy"), ("pair", "quaternion"), ("pair", "matrix")])
def test_graph_batch_from_stored_rows_equals_the_dataset_batch(folder, mode, connectivity, design, orientation):
    """The in-memory batch of the samples' D-H rows and poses, read from the Parquet files (float64), is the
    dataset's batch bit for bit; the link lengths come from the D-H rows and the family, not the manifest."""
    graphs = ManipulatorGraphs(folder, "train", mode=mode, connectivity=connectivity, edge_features=design,
                               orientation=orientation)
    _, rows = train_rows(folder)
    index = torch.tensor([17, 3, 399, 250, 3, 207])
    picked = rows.iloc[index.numpy()]
    dh = {k: torch.tensor(picked[[f"{k}_{i}" for i in (1, 2, 3)]].to_numpy()) for k in DH_FIELDS}
    theta = torch.tensor(picked[[f"theta_{i}" for i in (1, 2, 3)]].to_numpy())
    refs = graphs.store["theta_ref"][index] if mode == "rg" else None  # drawn at processing, not stored in Parquet
    mem = graph_batch(dh, torch.tensor(picked[list(POSE_COLUMNS)].to_numpy()), refs,
                      length=Family.from_dict(read_manifest(folder)["family"]), mode=mode, connectivity=connectivity,
                      edge_features=design, orientation=orientation, theta=theta,
                      config_id=torch.tensor(picked["config_id"].to_numpy()), sample=index)
    assert_same_batch(mem, graphs.batch(index))


@pytest.mark.parametrize("mode", ["de", "rg"])
def test_graph_batch_of_one_configurations_table_equals_the_dataset_batch(folder, mode):
    graphs = ManipulatorGraphs(folder, "train", mode=mode, connectivity="full", orientation="matrix")
    train, _ = train_rows(folder)
    conf = train[1]
    index = torch.nonzero(graphs.store["config_id"] == conf["config_id"])[::7, 0]
    store = graphs.store
    mem = graph_batch(DHTable(**{k: np.array(conf["dh"][k]) for k in DH_FIELDS}), store["pose"][index],
                      store["theta_ref"][index] if mode == "rg" else None, length=load_family("dof3"), mode=mode,
                      connectivity="full", edge_features="pair", orientation="matrix", theta=store["theta"][index],
                      config_id=store["config_id"][index], sample=index)
    assert_same_batch(mem, graphs.batch(index))


def test_link_lengths_of_the_stored_rows_are_the_manifests(folder):
    graphs = ManipulatorGraphs(folder, "validation", mode="de")
    tables = graphs.chain_tables()
    assert torch.equal(link_lengths(tables["a"], tables["d"], load_family("dof3")), tables["length"])


def test_loader_covers_the_split_and_reshuffles_by_epoch(folder):
    graphs = ManipulatorGraphs(folder, "train")
    indices = torch.arange(100, 400)
    loader = fast_loader(graphs, indices, batch_size=64, shuffle=True, seed=3)
    epochs = []
    for epoch in range(3):
        loader.sampler.set_epoch(epoch)  # as Lightning does at the start of every epoch
        epochs.append(torch.cat([b.sample for b in loader]))
    for order in epochs:
        assert sorted(order.tolist()) == indices.tolist()
    assert not torch.equal(epochs[0], epochs[1]) and not torch.equal(epochs[1], epochs[2])
    # A fresh loader (a resumed run) set to epoch 2 draws epoch 2's order: the data order survives a restart.
    again = fast_loader(graphs, indices, batch_size=64, shuffle=True, seed=3)
    again.sampler.set_epoch(2)
    assert torch.equal(torch.cat([b.sample for b in again]), epochs[2])
    other = fast_loader(graphs, indices, batch_size=64, shuffle=True, seed=4)
    other.sampler.set_epoch(2)
    assert not torch.equal(torch.cat([b.sample for b in other]), epochs[2])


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


@pytest.mark.parametrize("orientation", ["quaternion", "matrix"])
def test_singularity_free_orientation_inputs_from_parquet_rows(folder, orientation):
    from tests.closed_form import rpy_matrix

    graphs = ManipulatorGraphs(folder, "train", mode="rg", orientation=orientation)
    _, rows = train_rows(folder)
    index = torch.tensor([0, 5, 250, 399])
    x = graphs.batch(index).x.reshape(4, 3, -1)
    assert graphs.num_node_features == {"quaternion": 9, "matrix": 14}[orientation] == x.shape[-1]
    expected_xyz = rows.iloc[index.numpy()][["x", "y", "z"]].to_numpy()
    for node in range(3):
        np.testing.assert_allclose(x[:, node, :3].numpy(), expected_xyz, atol=1e-6)
    if orientation == "quaternion":
        expected = rows.iloc[index.numpy()][["qw", "qx", "qy", "qz"]].to_numpy()
    else:  # the rotation matrix of the stored roll, pitch, yaw, row by row
        expected = rpy_matrix(rows.iloc[index.numpy()][["roll", "pitch", "yaw"]].to_numpy()).reshape(4, 9)
    np.testing.assert_allclose(x[:, 0, 3:-2].numpy(), expected, atol=1e-5)
    np.testing.assert_allclose(x[:, :, -2].numpy(), rows.iloc[index.numpy()][[f"theta_off_{i}" for i in (1, 2, 3)]]
                               .to_numpy(), atol=1e-6)
    np.testing.assert_allclose(x[:, :, -1].numpy(), graphs.store["theta_ref"][index].numpy())


@pytest.mark.parametrize("family", ["dof3", "dof5", "dof6"])
@pytest.mark.parametrize("connectivity", ["neighbour", "full"])
def test_every_link_reaches_both_ends_of_an_edge(family, connectivity):
    """With the default ``pair`` design, each link's length and twist sit on edges both as sender and as receiver
    (N and F): a change of any one link of a family changes the graph."""
    from graphmatic_pl.data.graphs import edge_table

    n = len(load_family(family).joints)
    template = edge_template(n, connectivity)
    alpha, length = torch.rand(1, n, dtype=torch.float64), torch.rand(1, n, dtype=torch.float64) + 0.05
    base = edge_table(alpha, length, template, "pair")[0]
    for i in range(n):
        longer = length.clone()
        longer[0, i] += 0.01
        changed = (edge_table(alpha, longer, template, "pair")[0] != base)
        # columns [alpha_i, U_i, alpha_j, U_j]: U_i changes on the link's outgoing edges, U_j on its incoming ones
        assert changed[:, 1].tolist() == (template[0] == i).tolist()
        assert changed[:, 3].tolist() == (template[1] == i).tolist()
        assert changed[:, 1].any() and changed[:, 3].any() and not changed[:, [0, 2]].any()
