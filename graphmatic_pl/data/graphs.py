"""Manipulator graphs: one graph per sample, one node per joint, and fast batches of them.

Node i carries the target pose and the joint's angular offset, ``[x, y, z, roll, pitch, yaw, theta_off_i]``
(plus ``theta_ref_i`` for reference-guided ``rg`` mode); the target is ``theta_i`` (radians). The paper's
Euler angles can be replaced by a singularity-free orientation (``orientation``, :data:`ORIENTATIONS`):
the unit quaternion ``qw, qx, qy, qz`` or the nine entries of the rotation matrix, row by row.
A directed edge i -> j (sender i, receiver j) carries link geometry, chosen by ``edge_features``
(:data:`EDGE_FEATURES`; ``docs/data.md`` compares them by training):

* ``pair`` (default): ``[alpha_i, U_i, alpha_j, U_j]``, the twist and link length of both ends' links;
* ``receiver``: ``[alpha_j, U_j]``, the receiver's own link;
* ``sender``: ``[alpha_i, U_i]``, the sender's link (the paper's "alpha_i, l_i" read literally). In DE
  mode it makes joints 1 and 3 of ``dof3`` indistinguishable: equal node features, and one edge each,
  from joint 2, carrying the same link;
* ``sender_hop``: ``[alpha_i, U_i, j - i]``, the sender's link and the signed hop along the chain.

With ``neighbour`` connectivity the edges are the chain in both directions; with ``full`` every ordered
pair.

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
from typing import Literal

import numpy as np
import torch
from torch import Tensor
from torch_geometric.data import Batch, Data, InMemoryDataset
from torch_geometric.io import fs

from graphmatic_pl.data.storage import MANIFEST, POSE_COLUMNS, read_manifest, read_samples
from graphmatic_pl.errors import UserInputError

__all__ = [
    "ManipulatorGraphs", "edge_template", "edge_table", "node_feature_count", "orientation_features", "EDGE_FEATURES",
    "ORIENTATIONS", "SPLIT_ROLES", "IndexLoaderDataset", "BatchIndexSampler", "fast_loader",
]

Mode = Literal["de", "rg"]
Connectivity = Literal["neighbour", "full"]
EdgeFeatures = Literal["pair", "receiver", "sender", "sender_hop"]
#: Orientation inputs of the nodes and their sizes (see the module docstring).
ORIENTATIONS = {"rpy": 3, "quaternion": 4, "matrix": 9}
#: Edge feature designs and their sizes (see the module docstring).
EDGE_FEATURES = {"pair": 4, "receiver": 2, "sender": 2, "sender_hop": 3}
DEFAULT_EDGE_FEATURES = "pair"
#: Which configuration roles of the manifest make up each split of stored graphs.
SPLIT_ROLES = {"train": "train", "extrapolation": "extrapolation", "validation": "validation"}
_PROCESSING_VERSION = 1
#: The class PyG's ``Batch`` metaclass builds for batches of ``Data``. Constructing it directly skips the
#: metaclass's per-call class lookup and ``inspect.signature`` (about 0.15 ms, a third of a fast batch).
_DataBatch = type(Batch())


def edge_template(num_nodes: int, connectivity: Connectivity) -> Tensor:
    """Edges of one graph, shape (2, E), rows (sender, receiver).

    ``neighbour``: (0,1), (1,0), (1,2), (2,1), ...; ``full``: every ordered pair i != j, by sender.
    """
    if connectivity == "neighbour":
        pairs = [(i, j) for i in range(num_nodes - 1) for (i, j) in ((i, i + 1), (i + 1, i))]
    elif connectivity == "full":
        pairs = [(i, j) for i in range(num_nodes) for j in range(num_nodes) if i != j]
    else:
        raise ValueError(f"unknown connectivity {connectivity!r}: expected 'neighbour' or 'full'")
    return torch.tensor(pairs, dtype=torch.long).reshape(-1, 2).t().contiguous()


def node_feature_count(mode: Mode, orientation: str = "rpy") -> int:
    """Node feature size: position, orientation, theta_off (and theta_ref in RG mode)."""
    return 3 + ORIENTATIONS[orientation] + 1 + (mode == "rg")


def orientation_features(pose: Tensor, orientation: str) -> Tensor:
    """The orientation input of stored poses ``(S, 10)`` (``x, y, z, roll, pitch, yaw, qw, qx, qy, qz``):
    ``(S, 3)`` roll, pitch, yaw, ``(S, 4)`` the quaternion or ``(S, 9)`` the rotation matrix row by row."""
    if orientation == "rpy":
        return pose[:, 3:6]
    if orientation == "quaternion":
        return pose[:, 6:10]
    from pytorch_kinematics.transforms import quaternion_to_matrix

    return quaternion_to_matrix(pose[:, 6:10].double()).reshape(-1, 9).to(pose.dtype)


def edge_table(alpha: Tensor, length: Tensor, template: Tensor, edge_features: EdgeFeatures) -> Tensor:
    """Edge features of every configuration, shape (C, E, F_e).

    Args:
        alpha: (C, n) D-H twists, radians.
        length: (C, n) link lengths U_i, metres.
        template: (2, E) edges of one graph, rows (sender, receiver), see :func:`edge_template`.
        edge_features: the design, one of :data:`EDGE_FEATURES`.
    """
    sender, receiver = template
    if edge_features not in EDGE_FEATURES:
        raise UserInputError(f"edge_features '{edge_features}': expected one of {', '.join(EDGE_FEATURES)}")
    ends = {"pair": (sender, receiver), "receiver": (receiver,), "sender": (sender,), "sender_hop": (sender,)}
    parts = [feature[:, end] for end in ends[edge_features] for feature in (alpha, length)]
    if edge_features == "sender_hop":
        parts.append((receiver - sender).to(alpha.dtype).expand(alpha.shape[0], -1))
    return torch.stack(parts, dim=-1)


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
            not wrapped, as in the paper (default: ``10.0``).
        ref_seed (int): seed of the references (default: ``0``).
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
        orientation: Literal["rpy", "quaternion", "matrix"] = "rpy",
        ref_range_deg: float = 10.0,
        ref_seed: int = 0,
    ) -> None:
        if split not in SPLIT_ROLES:
            raise UserInputError(f"split '{split}': expected one of {', '.join(SPLIT_ROLES)}")
        if mode not in ("de", "rg"):
            raise UserInputError(f"mode '{mode}': expected 'de' or 'rg'")
        if connectivity not in ("neighbour", "full"):
            raise UserInputError(f"connectivity '{connectivity}': expected 'neighbour' or 'full'")
        if edge_features not in EDGE_FEATURES:
            raise UserInputError(f"edge_features '{edge_features}': expected one of {', '.join(EDGE_FEATURES)}")
        if orientation not in ORIENTATIONS:
            raise UserInputError(f"orientation '{orientation}': expected one of {', '.join(ORIENTATIONS)}")
        self.orientation = orientation
        if pre_transform is not None or pre_filter is not None:
            raise ValueError("ManipulatorGraphs builds graphs on the fly: pre_transform and pre_filter must be None")
        self.split, self.mode, self.connectivity, self.edge_features = split, mode, connectivity, edge_features
        self.ref_range_deg, self.ref_seed = float(ref_range_deg), int(ref_seed)
        self.manifest = read_manifest(Path(root))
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
            store["theta_ref"] = (theta.double() + torch.deg2rad(offset)).float()
        confs = sorted(self.configurations, key=lambda c: c["config_id"])
        tables = {
            "config_ids": torch.tensor([c["config_id"] for c in confs]),
            "a": torch.tensor([c["dh"]["a"] for c in confs], dtype=torch.float64),
            "d": torch.tensor([c["dh"]["d"] for c in confs], dtype=torch.float64),
            "alpha": torch.tensor([c["dh"]["alpha"] for c in confs], dtype=torch.float64),
            "theta_off": torch.tensor([c["dh"]["theta_off"] for c in confs], dtype=torch.float64),
            "length": torch.tensor([c["link_lengths"] for c in confs], dtype=torch.float64),
        }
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
        self._topology: dict[int, tuple[Tensor, Tensor, Tensor]] = {}

    @property
    def _x(self) -> Tensor:
        """Node features of every sample, (S, n, F), built on first use.

        Once built, a batch is one index_select, which keeps loading a small fraction of a training step
        (n x F x 4 bytes a sample, 192 B for 6 DOF RG). Built lazily so that an instance made only to
        process the raw files (``prepare_data``) does not pay for it.
        """
        if self._node_features is None:
            store, n = self.store, self.num_joints
            x = torch.empty(len(store["theta"]), n, self.num_node_features)
            k = 3 + ORIENTATIONS[self.orientation]
            x[:, :, :3] = store["pose"][:, None, :3]
            x[:, :, 3:k] = orientation_features(store["pose"], self.orientation)[:, None, :]
            x[:, :, k] = self.tables["theta_off"].float()[store["config_row"]]
            if self.mode == "rg":
                x[:, :, k + 1] = store["theta_ref"]
            self._node_features = x
        return self._node_features

    def _batch_topology(self, size: int) -> tuple[Tensor, Tensor, Tensor]:
        """``edge_index``, ``batch`` and ``ptr`` of a batch of ``size`` graphs, cached (shared, do not modify)."""
        if size not in self._topology:
            n = self.num_joints
            offsets = torch.arange(size) * n
            edge_index = (self.template[:, None, :] + offsets[None, :, None]).reshape(2, -1)
            if len(self._topology) > 4:  # full batches and a few last-batch sizes
                self._topology.clear()
            self._topology[size] = (edge_index, torch.arange(size).repeat_interleave(n), torch.arange(size + 1) * n)
        return self._topology[size]

    def len(self) -> int:
        return self.store["theta"].shape[0]

    @property
    def num_node_features(self) -> int:
        return node_feature_count(self.mode, self.orientation)

    @property
    def num_edge_features(self) -> int:
        return EDGE_FEATURES[self.edge_features]

    def get(self, idx: int) -> Data:
        batch = self.batch(torch.tensor([idx]))
        data = Data(x=batch.x, edge_index=self.template.clone(), edge_attr=batch.edge_attr, y=batch.y,
                    config_id=batch.config_id, pose=batch.pose, sample=batch.sample)
        return data

    # --- fast batches --------------------------------------------------------------------------------

    def batch(self, index: Tensor | Sequence[int]) -> Batch:
        """The ``Batch`` of graphs ``index``, cut from the stored tensors.

        Equal to ``Batch.from_data_list([self[i] for i in index])`` (the tests check it) at a small
        fraction of the cost.

        Args:
            index: (B,) sample indices.

        Returns:
            A ``Batch`` with ``x`` (B n, F), ``edge_index`` (2, B E), ``edge_attr`` (B E, F_e), ``y`` (B n,)
            joint angles, ``batch`` (B n,), ``ptr`` (B + 1,), and per graph ``config_id`` (B,),
            ``pose`` (B, 10) and ``sample`` (B,) (the index in this dataset), and ``edge_template`` (2, E),
            the edges of one graph, which all graphs share.
        """
        index = torch.as_tensor(index, dtype=torch.long)
        size, n = len(index), self.num_joints
        store = self.store
        rows = store["config_row"].index_select(0, index)
        edge_index, batch_vector, ptr = self._batch_topology(size)
        batch = type.__call__(  # = Batch(...), see _DataBatch
            _DataBatch,
            x=self._x.index_select(0, index).reshape(size * n, -1),
            edge_index=edge_index,
            edge_attr=self._edge_table.index_select(0, rows).reshape(size * self.template.shape[1], -1),
            y=store["theta"].index_select(0, index).reshape(-1),
            config_id=store["config_id"].index_select(0, index),
            pose=store["pose"].index_select(0, index),
            sample=index,
            batch=batch_vector,
            ptr=ptr,
            edge_template=self.template,  # every graph's edges: the model's fast path (forward_uniform)
        )
        batch._num_graphs = size
        return batch

    def chain_tables(self) -> dict[str, Tensor]:
        """Per-configuration D-H rows (float64): ``config_ids`` (C,), ``a``, ``d``, ``alpha``, ``theta_off``
        and ``length`` (C, n)."""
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
