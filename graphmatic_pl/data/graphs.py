"""Manipulator graphs of a generated dataset: one graph per sample, one node per joint, and fast batches.

What a graph carries (node and edge features, :data:`EDGE_FEATURES`, :data:`ORIENTATIONS`) is built by
:mod:`graphmatic_pl.data.features`, which also builds graphs without a dataset (:func:`graph_batch`);
its functions are re-exported here for the code written before it existed.

Storage is compact: per sample the pose, theta (and theta_ref) and a configuration row; per configuration
the D-H rows. All graphs share one topology, so :meth:`ManipulatorGraphs.batch` cuts a
``torch_geometric.data.Batch`` of B graphs from these tensors with one edge template offset per graph;
``dataset[i]`` builds the same graph as a ``Data`` object for PyG's own tools.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch
from torch import Tensor
from torch_geometric.data import Batch, Data, InMemoryDataset
from torch_geometric.io import fs

from graphmatic_pl.data.features import (
    DEFAULT_EDGE_FEATURES,
    DH_FIELDS,
    EDGE_FEATURES,
    ORIENTATIONS,
    Connectivity,
    EdgeFeatures,
    Mode,
    Orientation,
    batch_topology,
    check_feedback,
    check_settings,
    edge_table,
    edge_template,
    graph_batch,
    node_feature_count,
    node_features,
    orientation_features,
    reference_feedback,
    uniform_batch,
)
from graphmatic_pl.data.storage import MANIFEST, POSE_COLUMNS, read_manifest, read_samples
from graphmatic_pl.errors import UserInputError
from graphmatic_pl.kinematics.family import Family

__all__ = [
    "ManipulatorGraphs", "SPLIT_ROLES", "IndexLoaderDataset", "BatchIndexSampler", "fast_loader",
    # re-exported from graphmatic_pl.data.features
    "edge_template", "edge_table", "node_feature_count", "orientation_features", "graph_batch", "EDGE_FEATURES",
    "DEFAULT_EDGE_FEATURES", "ORIENTATIONS",
]

#: Which configuration roles of the manifest make up each split of stored graphs.
SPLIT_ROLES = {"train": "train", "extrapolation": "extrapolation", "validation": "validation"}
_PROCESSING_VERSION = 1


class ManipulatorGraphs(InMemoryDataset):
    r"""GraphMatic graphs of one split of a generated dataset (Pandey et al., "The Road to Learning
    Explainable Inverse Kinematic Models").

    Args:
        root (str): the dataset folder written by ``python -m graphmatic_pl generate`` (its Parquet files
            are the raw files; processed tensors go to ``root/processed``).
        split (str): ``"train"``, ``"extrapolation"`` or ``"validation"`` (default: ``"train"``).
        transform (callable, optional): applied to every ``Data`` returned by indexing (default: ``None``).
        pre_transform, pre_filter: not supported (graphs are built on the fly from compact tensors);
            must be ``None``.
        force_reload (bool): re-process even if the processed file exists (default: ``False``).
        mode (str): ``"de"`` (direct estimation) or ``"rg"`` (reference guided) (default: ``"rg"``).
        connectivity (str): ``"neighbour"`` or ``"full"`` (default: ``"neighbour"``).
        edge_features (str): what an edge carries, one of :data:`EDGE_FEATURES` (default: ``"pair"``).
        orientation (str): the nodes' orientation input, one of :data:`ORIENTATIONS` (default: ``"rpy"``,
            the paper's).
        ref_range_deg (float): RG references are ``theta + U(-ref_range_deg, ref_range_deg)`` degrees,
            not wrapped, as in the paper (default: ``10.0``); a sliding joint's the same share of its travel as
            that is of a turn (``ref_range_deg / 360`` of it).
        ref_seed (int): seed of the references (default: ``0``).
        feedback (bool): the nodes also carry the references' pose error (ours, RG only, see
            :mod:`graphmatic_pl.data.features`) (default: ``False``, the paper's graphs).
    """

    def __init__(
        self,
        root: str | Path,
        split: str = "train",
        transform: Callable | None = None,
        pre_transform: Callable | None = None,
        pre_filter: Callable | None = None,
        force_reload: bool = False,
        *,
        mode: Mode = "rg",
        connectivity: Connectivity = "neighbour",
        edge_features: EdgeFeatures = DEFAULT_EDGE_FEATURES,
        orientation: Orientation = "rpy",
        ref_range_deg: float = 10.0,
        ref_seed: int = 0,
        feedback: bool = False,
    ) -> None:
        if split not in SPLIT_ROLES:
            raise UserInputError(f"split '{split}': expected one of {', '.join(SPLIT_ROLES)}")
        check_settings(mode, connectivity, edge_features, orientation)
        check_feedback(mode, feedback)
        self.orientation, self.feedback = orientation, bool(feedback)
        if pre_transform is not None or pre_filter is not None:
            raise ValueError("ManipulatorGraphs builds graphs on the fly: pre_transform and pre_filter must be None")
        self.split, self.mode, self.connectivity, self.edge_features = split, mode, connectivity, edge_features
        self.ref_range_deg, self.ref_seed = float(ref_range_deg), int(ref_seed)
        self.manifest = read_manifest(Path(root))
        #: (n,) bool, the family's sliding joints, or ``None`` (every joint revolute).
        # a manifest's family is parsed only where it has a slide: a dataset of an older layout loads as it did
        slides = any(row.get("type") == "prismatic" for row in self.manifest["family"].get("joints", ()))
        self._family = Family.from_dict(self.manifest["family"], source=str(root)) if slides else None
        self.slides = self._family.prismatic if slides else None
        self.configurations = [c for c in self.manifest["configurations"] if c["role"] == SPLIT_ROLES[split]]
        if not self.configurations:
            raise UserInputError(f"dataset '{root}' has no {split} configurations")
        super().__init__(str(root), transform, None, None, log=False, force_reload=force_reload)
        self.load(self.processed_paths[0])

    # --- PyG dataset protocol -----------------------------------------------------------------------

    @property
    def raw_dir(self) -> str:
        return self.root

    @property
    def raw_file_names(self) -> list[str]:
        return [MANIFEST, *sorted({c["file"] for c in self.configurations})]

    @property
    def processed_dir(self) -> str:
        return str(Path(self.root) / "processed")

    @property
    def processed_file_names(self) -> list[str]:
        # Every setting that changes the tensors is in the name; the manifest digest ties it to the raw data.
        ref = f"_ref{self.ref_range_deg:g}_seed{self.ref_seed}" if self.mode == "rg" else ""
        key = json.dumps([self.manifest.get("digest"), self.manifest["files"], _PROCESSING_VERSION], sort_keys=True)
        tag = hashlib.sha256(key.encode()).hexdigest()[:8]
        return [f"{self.split}_{self.mode}_{self.connectivity}{ref}_{tag}.pt"]

    def download(self) -> None:
        raise UserInputError(f"dataset '{self.root}' is missing files; generate it with "
                             "'python -m graphmatic_pl generate'")

    def process(self) -> None:
        joints = self.manifest["family"]["joints"]
        n = len(joints)
        rows, thetas, poses, conf_ids = [], [], [], []
        names = [f"theta_{i}" for i in range(1, n + 1)]
        for row, conf in enumerate(sorted(self.configurations, key=lambda c: c["config_id"])):
            table = read_samples(Path(self.root) / conf["file"], ["config_id", *names, *POSE_COLUMNS])
            ids = table.column("config_id").to_numpy()
            keep = ids == conf["config_id"]
            thetas.append(np.stack([table.column(c).to_numpy()[keep] for c in names], axis=1))
            poses.append(np.stack([table.column(c).to_numpy()[keep] for c in POSE_COLUMNS], axis=1))
            rows.append(np.full(int(keep.sum()), row))
            conf_ids.append(ids[keep])
        theta = torch.from_numpy(np.concatenate(thetas)).float()
        store = {
            "pose": torch.from_numpy(np.concatenate(poses)).float(),
            "theta": theta,
            "config_row": torch.from_numpy(np.concatenate(rows)).long(),
            "config_id": torch.from_numpy(np.concatenate(conf_ids)).long(),
        }
        if self.mode == "rg":
            # Seeded per split so that the splits' references are independent draws.
            gen = torch.Generator().manual_seed(self.ref_seed * 1000 + list(SPLIT_ROLES).index(self.split))
            offset = (torch.rand(theta.shape, generator=gen, dtype=torch.float64) * 2 - 1) * self.ref_range_deg
            offset = torch.deg2rad(offset)
            if self.slides is not None:  # the same share of a slide's travel as ref_range_deg is of a turn
                travel = torch.tensor([hi - lo for lo, hi in (j.theta_range for j in self._family.joints)],
                                      dtype=torch.float64)
                offset = torch.where(torch.from_numpy(self.slides), offset / (2 * np.pi) * travel, offset)
            store["theta_ref"] = (theta.double() + offset).float()
        confs = sorted(self.configurations, key=lambda c: c["config_id"])
        tables = {
            "config_ids": torch.tensor([c["config_id"] for c in confs]),
            "a": torch.tensor([c["dh"]["a"] for c in confs], dtype=torch.float64),
            "d": torch.tensor([c["dh"]["d"] for c in confs], dtype=torch.float64),
            "alpha": torch.tensor([c["dh"]["alpha"] for c in confs], dtype=torch.float64),
            "theta_off": torch.tensor([c["dh"]["theta_off"] for c in confs], dtype=torch.float64),
            "length": torch.tensor([c["link_lengths"] for c in confs], dtype=torch.float64),
        }
        if self.slides is not None:
            tables["prismatic"] = torch.from_numpy(self.slides)
        # InMemoryDataset.save's layout (data, slices, class) plus the configuration tables, built from whole
        # tensors instead of millions of Data objects. No slices: every graph is one row of each tensor.
        fs.torch_save((store, {}, dict, tables), self.processed_paths[0])

    def load(self, path: str, data_cls: type = Data) -> None:
        out = fs.torch_load(path)
        store, self.slices, _, tables = out
        self.store = store
        self.tables = tables
        self.data = Data(**store)
        n = store["theta"].shape[1]
        self.num_joints = n
        self.template = edge_template(n, self.connectivity)
        # Edge features depend on the configuration only: built here, not stored, so the processed file is
        # the same for every design.
        self._edge_table = edge_table(tables["alpha"], tables["length"], self.template, self.edge_features).float()
        self._node_features: Tensor | None = None
        # (C, n, 4) D-H rows per configuration: batches carry them for the models that evaluate the chain (the
        # feedback rounds, the forward-kinematics loss).
        slides = tables.get("prismatic")
        self._dh_table = torch.stack([tables[k] for k in DH_FIELDS] + (
            [] if slides is None else [slides.to(torch.float64).expand_as(tables["a"])]), dim=-1)
        self._topology: dict[int, tuple[Tensor, Tensor, Tensor]] = {}

    @property
    def _x(self) -> Tensor:
        """Node features of every sample, (S, n, F), built on first use.

        Once built, a batch is one index_select, which keeps loading a small fraction of a training step
        (n x F x 4 bytes a sample, 192 B for 6 DOF RG). Built lazily so that an instance made only to
        process the raw files (``prepare_data``) does not pay for it.
        """
        if self._node_features is None:
            store = self.store
            theta_off = self.tables["theta_off"].float()[store["config_row"]]
            error = None
            if self.feedback:
                rows = {k: self.tables[k][store["config_row"]] for k in DH_FIELDS}
                if "prismatic" in self.tables:
                    rows["prismatic"] = self.tables["prismatic"]
                error = reference_feedback(store["theta_ref"], rows, store["pose"])
            self._node_features = node_features(store["pose"], theta_off, store.get("theta_ref"),
                                                orientation=self.orientation, feedback=error,
                                                slides=self.tables.get("prismatic"))
        return self._node_features

    def _batch_topology(self, size: int) -> tuple[Tensor, Tensor, Tensor]:
        """``edge_index``, ``batch`` and ``ptr`` of a batch of ``size`` graphs, cached (shared, do not modify)."""
        if size not in self._topology:
            if len(self._topology) > 4:  # full batches and a few last-batch sizes
                self._topology.clear()
            self._topology[size] = batch_topology(self.template, self.num_joints, size)
        return self._topology[size]

    def len(self) -> int:
        return self.store["theta"].shape[0]

    @property
    def num_node_features(self) -> int:
        return node_feature_count(self.mode, self.orientation, self.feedback, self.slides is not None)

    @property
    def num_edge_features(self) -> int:
        return EDGE_FEATURES[self.edge_features]

    def get(self, idx: int) -> Data:
        batch = self.batch(torch.tensor([idx]))
        return Data(x=batch.x, edge_index=self.template.clone(), edge_attr=batch.edge_attr, y=batch.y,
                    theta_ref=batch.theta_ref if self.mode == "rg" else None, config_id=batch.config_id,
                    pose=batch.pose, sample=batch.sample, dh=batch.dh)

    # --- fast batches --------------------------------------------------------------------------------

    def batch(self, index: Tensor | Sequence[int]) -> Batch:
        """The ``Batch`` of graphs ``index``, cut from the stored tensors.

        Equal to ``Batch.from_data_list([self[i] for i in index])`` (the tests check it) at a small
        fraction of the cost, and to :func:`graph_batch` of the samples' D-H rows, poses, references and
        angles, bit for bit: both are assembled by :func:`graphmatic_pl.data.features.uniform_batch`.

        Args:
            index: (B,) sample indices.

        Returns:
            A ``Batch`` with ``x`` (B n, F), ``edge_index`` (2, B E), ``edge_attr`` (B E, F_e), ``y`` (B n,)
            joint angles (radians), in RG mode ``theta_ref`` (B n,), the references (radians; a view of the
            last column of ``x``), ``batch`` (B n,), ``ptr`` (B + 1,), and per graph ``config_id`` (B,),
            ``pose`` (B, 10) and ``sample`` (B,) (the index in this dataset), ``dh`` (B, n, 4) (the float64 D-H
            rows ``a, d, alpha, theta_off`` of every graph), and ``edge_template`` (2, E),
            the edges of one graph, which all graphs share (the model's fast path, ``forward_uniform``).
        """
        index = torch.as_tensor(index, dtype=torch.long)
        store = self.store
        rows = store["config_row"].index_select(0, index)
        return uniform_batch(
            self._x.index_select(0, index),
            self._edge_table.index_select(0, rows),
            self.template,
            mode=self.mode,
            pose=store["pose"].index_select(0, index),
            sample=index,
            config_id=store["config_id"].index_select(0, index),
            y=store["theta"].index_select(0, index),
            topology=self._batch_topology(len(index)),
            dh=self._dh_table.index_select(0, rows),
        )

    def chain_tables(self) -> dict[str, Tensor]:
        """Per-configuration D-H rows (float64): ``config_ids`` (C,), ``a``, ``d``, ``alpha``, ``theta_off``
        and ``length`` (C, n), and ``prismatic`` (n,) bool where the family has sliding joints."""
        return self.tables

    def __repr__(self) -> str:
        return (f"{self.__class__.__name__}({len(self)}, split={self.split!r}, mode={self.mode!r}, "
                f"connectivity={self.connectivity!r}, edge_features={self.edge_features!r}, "
                f"orientation={self.orientation!r}, "
                f"joints={self.num_joints})")


class IndexLoaderDataset(torch.utils.data.Dataset):
    """Positions into ``indices``: ``dataset[k]`` is ``indices[k]``, and a tensor of positions gives a tensor."""

    def __init__(self, indices: Tensor) -> None:
        self.indices = torch.as_tensor(indices, dtype=torch.long)
        # The whole dataset in order (training on all samples, testing a split): positions are indices.
        self._identity = bool(torch.equal(self.indices, torch.arange(len(self.indices))))

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, k: int | Tensor) -> int | Tensor:
        if torch.is_tensor(k):
            return k if self._identity else self.indices.index_select(0, k)
        return int(self.indices[k])


class BatchIndexSampler(torch.utils.data.Sampler):
    """Yields whole batches of positions as tensors: slices of one permutation per epoch.

    No per-sample Python objects are made, so a batch of 5000 costs microseconds, not milliseconds.
    The permutation of epoch e is drawn from a generator seeded with ``(seed, e)``: Lightning calls
    :meth:`set_epoch` at the start of every epoch (also after resuming from a checkpoint, which thus
    continues with the data order of an uninterrupted run). Under DDP Lightning wraps a custom sampler in
    its ``DistributedSamplerWrapper``, which forwards ``set_epoch`` and hands every rank whole batches of
    this sampler; every rank draws the same permutation.

    Args:
        size: number of positions.
        batch_size: positions per batch.
        shuffle: a new random permutation every epoch (else positions in order).
        seed: seed of the permutations.
        drop_last: drop the last, smaller batch.
    """

    def __init__(self, size: int, batch_size: int, shuffle: bool = False, seed: int = 0, drop_last: bool = False):
        self.size, self.batch_size, self.shuffle, self.drop_last = size, batch_size, shuffle, drop_last
        self.seed, self.epoch = seed, 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        full, rest = divmod(self.size, self.batch_size)
        return full + (1 if rest and not self.drop_last else 0)

    def __iter__(self):
        if self.shuffle:
            # Seeds (seed, epoch) pairs apart: seed 0 epoch 1 and seed 1 epoch 0 must differ.
            generator = torch.Generator().manual_seed(self.seed * 1_000_003 + self.epoch)
            order = torch.randperm(self.size, generator=generator)
        else:
            order = torch.arange(self.size)
        for k in range(len(self)):
            yield order[k * self.batch_size:(k + 1) * self.batch_size]


class _FastCollate:
    def __init__(self, dataset: ManipulatorGraphs) -> None:
        self.dataset = dataset

    def __call__(self, index: Tensor | list[int]) -> Batch:
        return self.dataset.batch(index)


def fast_loader(
    dataset: ManipulatorGraphs,
    indices: Tensor | None = None,
    batch_size: int = 5000,
    shuffle: bool = False,
    seed: int = 0,
    drop_last: bool = False,
) -> torch.utils.data.DataLoader:
    """A ``DataLoader`` of fast batches of ``dataset[indices]`` (all samples by default).

    It is a plain ``torch.utils.data.DataLoader`` whose sampler yields whole batches
    (:class:`BatchIndexSampler`), so Lightning can distribute it over ranks; with ``shuffle`` it
    reshuffles every epoch, by ``seed`` and the epoch number Lightning sets (iterating it again outside
    Lightning repeats the epoch's order unless ``loader.sampler.set_epoch`` is called).
    """
    indices = torch.arange(len(dataset)) if indices is None else torch.as_tensor(indices, dtype=torch.long)
    return torch.utils.data.DataLoader(
        IndexLoaderDataset(indices),
        batch_size=None,  # the sampler yields whole batches
        sampler=BatchIndexSampler(len(indices), batch_size, shuffle=shuffle, seed=seed, drop_last=drop_last),
        collate_fn=_FastCollate(dataset),
        num_workers=0,  # a batch is a handful of tensor gathers: worker processes would only add IPC
    )
