"""The GraphMatic LightningDataModule: generate on first use, load graphs, split, batch."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import lightning as L
import torch

from graphmatic_pl.data.features import EDGE_LENGTH_COLUMNS, ORIENTATIONS
from graphmatic_pl.data.generate import GenerationSpec, generate_dataset
from graphmatic_pl.data.graphs import (
    DEFAULT_EDGE_FEATURES,
    EDGE_FEATURES,
    ManipulatorGraphs,
    fast_loader,
    node_feature_count,
)
from graphmatic_pl.errors import UserInputError
from graphmatic_pl.kinematics.family import load_family

__all__ = ["GraphMaticDataModule", "SPLITS", "LEGACY_SETTINGS", "GRAPH_SETTINGS"]

#: Evaluation splits by name: the early-stop 20 % of the training configurations, the paper's
#: validation set (unseen link lengths inside the training range) and its test set (extrapolation).
SPLITS = ("early_stop", "validation", "extrapolation")
#: The data settings that shape a model's graphs: a trained model takes graphs built with the same values.
GRAPH_SETTINGS = ("family", "mode", "connectivity", "edge_features", "orientation", "feedback")
#: What checkpoints from before ``edge_features``, ``orientation`` and ``length_sampling`` existed were trained
#: with: the sender's link, roll-pitch-yaw, the clipped reading of the link-length rule.
LEGACY_SETTINGS = {"edge_features": "sender", "orientation": "rpy", "length_sampling": "clipped", "feedback": False}


class GraphMaticDataModule(L.LightningDataModule):
    """Data of one manipulator family: generated if missing, split 80/20 into train / early-stop.

    Args:
        family: ``dof3``, ``dof5``, ``dof6`` or the path of a family YAML file.
        root: data root; the dataset folder name encodes all generation arguments.
        samples_per_config: accepted samples per configuration (paper: 0.5 M, 1 M, 2 M).
        configs: configurations (one extrapolation, the rest training).
        validation_samples: samples of the validation set (paper: 10,000).
        validation_configs: configurations the validation samples are spread over.
        seed: generation seed.
        length_sampling: reading of the link-length rule, ``rule``, ``clipped`` or ``uniform``
            (default: ``None``, the family file's own; see ``docs/data.md``).
        batch_size: graphs per training batch (paper: 5000).
        mode: ``de`` (direct estimation) or ``rg`` (reference guided).
        connectivity: ``neighbour`` or ``full``.
        edge_features: what an edge i -> j carries: ``pair`` (``[alpha_i, U_i, alpha_j, U_j]``),
            ``receiver``, ``sender`` or ``sender_hop`` (see :mod:`graphmatic_pl.data.graphs`).
        orientation: the nodes' orientation input: ``rpy`` (the paper's Euler angles), ``quaternion`` or
            ``matrix`` (the rotation matrix's nine entries).
        feedback: the nodes also carry the pose error of theta_ref (ours, RG only; see
            :mod:`graphmatic_pl.data.features`) (default: ``False``, the paper's graphs).
        early_stop_fraction: share of the training samples held out for early stopping (paper: 0.2).
        split_seed: seed of the train / early-stop split and of the shuffling.
        ref_range_deg: RG references are theta + U(-ref_range_deg, ref_range_deg) degrees (paper: 10).
        ref_seed: seed of the RG references.
        test_split: split used by ``test`` and ``predict``: one of :data:`SPLITS`.
        eval_batch_size: graphs per evaluation batch (default: 4 x ``batch_size``).
        workers: generation processes (the data do not depend on it).
    """

    def __init__(
        self,
        family: str = "dof3",
        root: str = "data",
        samples_per_config: int = 500_000,
        configs: int = 10,
        validation_samples: int = 10_000,
        validation_configs: int = 10,
        seed: int = 0,
        length_sampling: Literal["rule", "clipped", "uniform"] | None = None,
        batch_size: int = 5000,
        mode: Literal["de", "rg"] = "rg",
        connectivity: Literal["neighbour", "full"] = "neighbour",
        edge_features: Literal["pair", "receiver", "sender", "sender_hop"] = DEFAULT_EDGE_FEATURES,
        orientation: Literal["rpy", "quaternion", "matrix"] = "rpy",
        feedback: bool = False,
        early_stop_fraction: float = 0.2,
        split_seed: int = 0,
        ref_range_deg: float = 10.0,
        ref_seed: int = 0,
        test_split: Literal["early_stop", "validation", "extrapolation"] = "extrapolation",
        eval_batch_size: int | None = None,
        workers: int = 1,
    ) -> None:
        super().__init__()
        self.save_hyperparameters()
        if batch_size < 1:
            raise UserInputError(f"data.batch_size {batch_size}: expected >= 1")
        if not 0.0 < early_stop_fraction < 1.0:
            raise UserInputError(f"data.early_stop_fraction {early_stop_fraction}: expected a fraction in (0, 1)")
        self._spec: GenerationSpec | None = None
        self._graphs: dict[str, ManipulatorGraphs] = {}
        self._indices: dict[str, torch.Tensor] = {}

    # Sizes the model needs, known without loading anything (linked into the model's arguments).
    @property
    def num_node_features(self) -> int:
        return node_feature_count(self.hparams.mode, self.hparams.orientation, self.hparams.feedback,
                                  self.spec().family.prismatic is not None)

    @property
    def num_pose_features(self) -> int:
        """The pose's columns at the start of every node's features: x, y, z and the orientation's."""
        return 3 + ORIENTATIONS[self.hparams.orientation]

    @property
    def num_edge_features(self) -> int:
        return EDGE_FEATURES[self.hparams.edge_features]

    @property
    def edge_length_columns(self) -> list[int]:
        """The edge features' columns that hold a link length U (``model.message_lengths: linear``)."""
        return list(EDGE_LENGTH_COLUMNS[self.hparams.edge_features])

    @property
    def num_joints(self) -> int:
        """Joints of the family's arms (the flow head's dimension)."""
        return self.spec().family.dof

    def spec(self) -> GenerationSpec:
        """The generation request of these data (the family file is read once)."""
        if self._spec is None:
            self._spec = self._make_spec()
        return self._spec

    def _make_spec(self) -> GenerationSpec:
        h = self.hparams
        family = load_family(h.family).with_length_sampling(h.length_sampling)
        return GenerationSpec(family, samples_per_config=h.samples_per_config, configs=h.configs,
                              validation_samples=h.validation_samples, validation_configs=h.validation_configs,
                              seed=h.seed)

    @property
    def folder(self) -> Path:
        return Path(self.hparams.root) / self.spec().folder_name()

    def _load(self, split: str) -> ManipulatorGraphs:
        h = self.hparams
        return ManipulatorGraphs(self.folder, split, mode=h.mode, connectivity=h.connectivity,
                                 edge_features=h.edge_features, orientation=h.orientation,
                                 ref_range_deg=h.ref_range_deg, ref_seed=h.ref_seed, feedback=h.feedback)

    def _stored_split(self, split: str) -> str:
        if split not in SPLITS:
            raise UserInputError(f"split '{split}': expected one of {', '.join(SPLITS)}")
        if split == "validation" and self.hparams.validation_samples == 0:
            raise UserInputError("split 'validation': this dataset has none (data.validation_samples is 0)")
        return "train" if split == "early_stop" else split

    def state_dict(self) -> dict:
        """What a checkpoint keeps of the data: the family itself (metres, radians), so that a checkpoint of a
        family file (``--data.family arm.yaml``) still knows its robot where that file is not (another folder,
        another machine): :meth:`graphmatic_pl.ik.LearnedIK.from_checkpoint` reads it."""
        return {"family": self.spec().family.to_dict()}

    def load_state_dict(self, state_dict: dict) -> None:
        """Nothing to restore: the family is read from the config, the stored copy serves the solver."""

    def prepare_data(self) -> None:
        # One process: generate the dataset if missing and process the graphs it will need.
        generate_dataset(self.spec(), self.hparams.root, workers=self.hparams.workers, progress=True)
        for split in {"train", self._stored_split(self.hparams.test_split)}:
            self._load(split)

    def setup(self, stage: str | None = None) -> None:
        train = self._load("train")
        generator = torch.Generator().manual_seed(self.hparams.split_seed)
        order = torch.randperm(len(train), generator=generator)
        held_out = max(1, round(self.hparams.early_stop_fraction * len(train)))
        self._graphs.update(train=train, early_stop=train)
        self._indices.update(train=order[held_out:], early_stop=order[:held_out].sort().values)
        if stage in ("test", "predict", None):
            split = self.hparams.test_split
            stored = self._stored_split(split)
            if stored != "train":
                if not (self.folder / "manifest.json").is_file():
                    raise UserInputError(f"split '{split}': dataset '{self.folder}' is missing")
                graphs = self._load(stored)
                self._graphs[split] = graphs
                self._indices[split] = torch.arange(len(graphs))

    def train_targets(self) -> torch.Tensor:
        """Joint angles of the training split (without the early-stop samples), (N, n) radians in [0, 2 pi): what
        the DE baselines are fitted on (see :class:`graphmatic_pl.metrics.PoseMetrics`)."""
        return self._graphs["train"].store["theta"][self._indices["train"]]

    def split_samples(self, split: str) -> dict[str, torch.Tensor]:
        """The stored per-sample tensors of a split (after :meth:`setup`): ``theta`` (S, n) radians, ``pose``
        (S, 10), ``config_id`` (S,) and, in RG mode, ``theta_ref`` (S, n) radians."""
        store, index = self._graphs[split].store, self._indices[split]
        keys = ("theta", "pose", "config_id", *(("theta_ref",) if self.hparams.mode == "rg" else ()))
        return {k: store[k][index] for k in keys}

    def split_indices(self, split: str) -> torch.Tensor:
        """The indices of a split's samples in :meth:`graphs` (after :meth:`setup`)."""
        return self._indices[split]

    def graphs(self, split: str) -> ManipulatorGraphs:
        """The stored graphs a split is drawn from (``early_stop`` draws from ``train``)."""
        return self._graphs[split]

    def _loader(self, split: str, train: bool = False):
        h = self.hparams
        batch = h.batch_size if train else (h.eval_batch_size or 4 * h.batch_size)
        return fast_loader(self._graphs[split], self._indices[split], batch_size=batch, shuffle=train,
                           seed=h.split_seed)

    def train_dataloader(self):
        return self._loader("train", train=True)

    def val_dataloader(self):
        return self._loader("early_stop")

    def test_dataloader(self):
        return self._loader(self.hparams.test_split)

    def predict_dataloader(self):
        return self._loader(self.hparams.test_split)
