"""Pose metrics over whole evaluated splits: R², position, Euler and geodesic orientation errors."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import lightning as L
import torch
from torch import Tensor
from torchmetrics.functional import r2_score

from graphmatic_pl.data.storage import write_json
from graphmatic_pl.kinematics.dh import dh_chain
from graphmatic_pl.kinematics.family import DHTable
from graphmatic_pl.kinematics.pose import pose_from_matrix
from graphmatic_pl.metrics.pose_errors import euler_error_deg, geodesic_error_deg, position_error_cm, summarize

__all__ = ["PoseMetrics", "pose_metrics", "forward_poses"]

#: Errors reported per split: name -> unit suffix used in the logged keys.
ERRORS = ("pos_err_cm", "orn_err_deg", "geo_err_deg")


def forward_poses(theta: Tensor, config_id: Tensor, tables: dict[str, Tensor]) -> Tensor:
    """End-effector poses of predicted joint angles, from each sample's pytorch_kinematics chain.

    Args:
        theta: (B, n) joint angles, radians.
        config_id: (B,) configuration of every sample.
        tables: per-configuration D-H rows (``config_ids`` (C,), ``a``, ``d``, ``alpha``, ``theta_off`` (C, n)).

    Returns:
        (B, 10) poses ``[x, y, z, roll, pitch, yaw, qw, qx, qy, qz]`` in float64.
    """
    poses = torch.empty(theta.shape[0], 10, dtype=torch.float64)
    theta = theta.detach().to("cpu", torch.float64)
    config_id = config_id.cpu()
    for row, cid in enumerate(tables["config_ids"].tolist()):
        mask = config_id == cid
        if not mask.any():
            continue
        table = DHTable(*(tables[k][row].numpy() for k in ("a", "d", "alpha", "theta_off")))
        chain = dh_chain(table, dtype=torch.float64)
        poses[mask] = pose_from_matrix(chain.forward_kinematics(theta[mask]).get_matrix())
    return poses


def pose_metrics(pred_theta: Tensor, target_theta: Tensor, target_pose: Tensor, config_id: Tensor,
                 tables: dict[str, Tensor]) -> dict[str, float]:
    """All metrics of one split.

    Args:
        pred_theta, target_theta: (B, n) joint angles, radians.
        target_pose: (B, 10) target poses (metres, radians, quaternion w, x, y, z).
        config_id: (B,) configuration of every sample.
        tables: per-configuration D-H rows, see :func:`forward_poses`.

    Returns:
        ``r2`` and ``<error>_<stat>`` for error in :data:`ERRORS` and stat in mean, std, median, p95, max.
    """
    pred_pose = forward_poses(pred_theta, config_id, tables)
    target_pose = target_pose.detach().cpu().double()
    errors = {
        "pos_err_cm": position_error_cm(pred_pose[:, :3], target_pose[:, :3]),
        "orn_err_deg": euler_error_deg(pred_pose[:, 3:6], target_pose[:, 3:6]),
        "geo_err_deg": geodesic_error_deg(pred_pose[:, 6:], target_pose[:, 6:]),
    }
    out = {"r2": float(r2_score(pred_theta.detach().cpu().double().flatten(),
                                target_theta.detach().cpu().double().flatten()))}
    for name, values in errors.items():
        out.update({f"{name}_{stat}": value for stat, value in summarize(values).items()})
    return out


class PoseMetrics(L.Callback):
    """Computes :func:`pose_metrics` on every evaluated split, over the whole split.

    Predictions of all batches (and, under DDP, of all ranks, without the distributed sampler's padding
    duplicates) are gathered before any metric is computed, so the numbers are those of the split, not a
    mean of per-batch or per-rank values. At the end of ``test`` it prints a table, writes
    ``metrics.json`` to the run folder and logs the hyperparameters with the final metrics.

    Args:
        on_early_stop: also compute the pose errors on the early-stop split during ``fit``
            (default: ``True``; R² and loss are logged by the module every epoch either way).
        every_n_epochs: compute them on the early-stop split every this many epochs (default: ``1``);
            forward kinematics of millions of samples costs seconds, comparable to a training epoch.
    """

    def __init__(self, on_early_stop: bool = True, every_n_epochs: int = 1) -> None:
        super().__init__()
        if every_n_epochs < 1:
            raise ValueError(f"every_n_epochs must be >= 1, got {every_n_epochs}")
        self.on_early_stop = on_early_stop
        self.every_n_epochs = every_n_epochs
        self._parts: list[dict[str, Tensor]] = []
        self.results: dict[str, dict[str, float]] = {}

    # --- collecting -------------------------------------------------------------------------------------

    def _collect(self, outputs: Any, batch) -> None:
        size = batch.num_graphs
        self._parts.append({
            "sample": batch.sample.detach(),
            "config_id": batch.config_id.detach(),
            "pred": outputs.detach().reshape(size, -1),
            "target": batch.y.detach().reshape(size, -1),
            "pose": batch.pose.detach(),
        })

    def on_validation_epoch_start(self, trainer, pl_module) -> None:
        self._parts = []

    def on_test_epoch_start(self, trainer, pl_module) -> None:
        self._parts = []

    def _early_stop_due(self, trainer) -> bool:
        if not self.on_early_stop or trainer.sanity_checking:
            return False
        last = trainer.current_epoch + 1 >= (trainer.max_epochs or 0) > 0
        return last or trainer.current_epoch % self.every_n_epochs == 0

    def on_validation_batch_end(self, trainer, pl_module, outputs, batch, batch_idx, dataloader_idx=0) -> None:
        if self._early_stop_due(trainer):
            self._collect(outputs, batch)

    def on_test_batch_end(self, trainer, pl_module, outputs, batch, batch_idx, dataloader_idx=0) -> None:
        self._collect(outputs, batch)

    def _gathered(self, pl_module) -> dict[str, Tensor]:
        local = {k: torch.cat([p[k] for p in self._parts]) for k in self._parts[0]}
        self._parts = []
        if pl_module.trainer.world_size > 1:
            local = _gather_uneven(pl_module, local)
        order = torch.argsort(local["sample"], stable=True)
        local = {k: v[order] for k, v in local.items()}
        first = torch.ones(len(order), dtype=torch.bool, device=order.device)
        first[1:] = local["sample"][1:] != local["sample"][:-1]
        return {k: v[first] for k, v in local.items()}

    def _compute(self, trainer, pl_module, split: str) -> None:
        if not self._parts:
            return
        data = self._gathered(pl_module)
        tables = trainer.datamodule.graphs(split).chain_tables()
        metrics = pose_metrics(data["pred"], data["target"], data["pose"], data["config_id"], tables)
        metrics["samples"] = float(len(data["sample"]))
        self.results[split] = metrics
        # Every rank holds the same gathered values: no further reduction.
        for key, value in metrics.items():
            if key != "samples":
                pl_module.log(f"{split}/{key}", value, sync_dist=False, rank_zero_only=False)

    def on_validation_epoch_end(self, trainer, pl_module) -> None:
        if self._early_stop_due(trainer):
            self._compute(trainer, pl_module, "early_stop")

    def on_test_epoch_end(self, trainer, pl_module) -> None:
        self._compute(trainer, pl_module, trainer.datamodule.hparams.test_split)

    # --- reporting --------------------------------------------------------------------------------------

    def on_test_end(self, trainer, pl_module) -> None:
        split = trainer.datamodule.hparams.test_split
        metrics = self.results.get(split)
        # trainer.log_dir broadcasts from rank 0 under DDP: every rank must ask for it.
        log_dir = trainer.log_dir
        if metrics is not None and trainer.is_global_zero:
            self._report(trainer, pl_module, split, metrics, Path(log_dir) if log_dir else Path.cwd())

    def _report(self, trainer, pl_module, split: str, metrics: dict[str, float], folder: Path) -> None:
        print(format_table(split, metrics))
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / "metrics.json"
        try:
            existing = json.loads(path.read_text()) if path.is_file() else {}
        except (OSError, json.JSONDecodeError):
            existing = {}  # a damaged file from an earlier run is replaced
        existing = existing if isinstance(existing, dict) else {}
        existing[split] = metrics
        write_json(existing, path)
        print(f"metrics written to {path}")
        logger = trainer.logger
        if logger is not None and hasattr(logger, "log_hyperparams"):
            hparams = {**dict(pl_module.hparams), **{f"data.{k}": v for k, v in trainer.datamodule.hparams.items()}}
            logger.log_hyperparams(hparams, {f"hparam/{split}/{k}": v for k, v in metrics.items()})
        _log_figures(trainer, split, metrics)


def _gather_uneven(pl_module, local: dict[str, Tensor]) -> dict[str, Tensor]:
    """All ranks' rows, also when ranks hold different numbers of them (all_gather needs equal shapes).

    Rows are padded to the largest count, gathered, and the padding dropped; samples that the distributed
    sampler repeated on several ranks are dropped later, by sample index.
    """
    count = torch.tensor([len(local["sample"])], device=local["sample"].device)
    counts = pl_module.all_gather(count).flatten().tolist()
    most = max(counts)
    out = {}
    for key, value in local.items():
        padded = value.new_zeros((most, *value.shape[1:]))
        padded[: len(value)] = value
        out[key] = pl_module.all_gather(padded)  # (world, most, ...)
    keep = torch.cat([torch.arange(most) < c for c in counts]).to(local["sample"].device)
    return {key: value.flatten(0, 1)[keep] for key, value in out.items()}


def format_table(split: str, metrics: dict[str, float]) -> str:
    """The metrics of one split as a fixed-width text table."""
    stats = ("mean", "std", "median", "p95", "max")
    lines = [f"{split}: {int(metrics.get('samples', 0)):,} samples, R² = {metrics['r2']:.5f}",
             f"{'error':<14}" + "".join(f"{s:>10}" for s in stats)]
    for name in ERRORS:
        lines.append(f"{name:<14}" + "".join(f"{metrics[f'{name}_{s}']:>10.3f}" for s in stats))
    return "\n".join(lines)


def _log_figures(trainer, split: str, metrics: dict[str, float]) -> None:
    """A bar chart of the error statistics in TensorBoard's Images tab."""
    experiment = getattr(trainer.logger, "experiment", None)
    if experiment is None or not hasattr(experiment, "add_figure"):
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stats = ("mean", "median", "p95", "max")
    fig, axes = plt.subplots(1, len(ERRORS), figsize=(12, 3.2))
    for ax, name in zip(axes, ERRORS):
        ax.bar(stats, [metrics[f"{name}_{s}"] for s in stats], color="#4c72b0")
        ax.set_title(name)
    fig.suptitle(f"{split}: pose errors")
    fig.tight_layout()
    experiment.add_figure(f"{split}/pose_errors", fig, global_step=trainer.global_step)
    plt.close(fig)
