"""Metrics over whole evaluated splits: R², position, Euler and geodesic orientation errors, baselines.

The pure functions (:func:`forward_poses`, :func:`split_errors`, :func:`pose_metrics`,
:func:`predictions_table`, the joint-angle measures of :mod:`graphmatic_pl.metrics.angles`) do the work;
:class:`PoseMetrics` gathers a split's predictions and calls them. Every figure of ``metrics.json`` follows
from the ``predictions.parquet`` it is written beside (the tests recompute them from it).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import pyarrow as pa
import torch
from torch import Tensor
from torchmetrics.functional import r2_score

from graphmatic_pl.data.storage import write_json, write_parquet
from graphmatic_pl.kinematics.dh import dh_chain
from graphmatic_pl.kinematics.family import DH_FIELDS, DHTable
from graphmatic_pl.kinematics.pose import pose_from_matrix
from graphmatic_pl.metrics.angles import angle_mse, angle_r2, wrapped_mean
from graphmatic_pl.metrics.pose_errors import euler_error_deg, geodesic_error_deg, position_error_cm, summarize

__all__ = ["PoseMetrics", "pose_metrics", "split_errors", "forward_poses", "reach_m", "predictions_table",
           "baseline_constants", "baseline_metrics",
           "PREDICTIONS", "ERRORS", "ANGLE_METRICS"]

#: Pose errors reported per split, named with their units: position (cm), position as a share of the
#: configuration's reach (the sum of its link lengths U_i, percent), Euler and geodesic orientation (deg).
ERRORS = ("pos_err_cm", "pos_err_reach_pct", "orn_err_deg", "geo_err_deg")
#: Joint-angle figures of a split: the paper's measure (angles as numbers) and the wrapped one
#: (:mod:`graphmatic_pl.metrics.angles`).
ANGLE_METRICS = ("loss", "r2", "loss_wrapped", "r2_wrapped")
#: Statistics of every error.
STATS = ("mean", "std", "median", "p95", "max")
#: File name of a split's per-sample predictions in its run folder.
PREDICTIONS = "predictions.parquet"
_POSE6 = ("x", "y", "z", "roll", "pitch", "yaw")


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
        table = DHTable(*(tables[k][row].numpy() for k in DH_FIELDS))
        chain = dh_chain(table, dtype=torch.float64)
        poses[mask] = pose_from_matrix(chain.forward_kinematics(theta[mask]).get_matrix())
    return poses


def config_rows(config_id: Tensor, tables: dict[str, Tensor]) -> Tensor:
    """The row of every sample's configuration in ``tables``, (B,) long, by one table lookup."""
    ids = tables["config_ids"].long()
    lookup = torch.full((int(ids.max()) + 1,), -1, dtype=torch.long)
    lookup[ids] = torch.arange(len(ids))
    return lookup[config_id.long().cpu()]


def reach_m(config_id: Tensor, tables: dict[str, Tensor]) -> Tensor:
    """The reach of every sample's configuration: the sum of its link lengths U_i, metres, (B,) float64."""
    return tables["length"].double().sum(1).index_select(0, config_rows(config_id, tables))


def split_errors(pred_theta: Tensor, target_pose: Tensor, config_id: Tensor,
                 tables: dict[str, Tensor]) -> dict[str, Tensor]:
    """Per-sample pose of the predicted joint angles and its errors against the target pose.

    Args:
        pred_theta: (B, n) predicted joint angles, radians.
        target_pose: (B, 10) target poses (metres, radians, quaternion w, x, y, z).
        config_id: (B,) configuration of every sample.
        tables: per-configuration D-H rows, see :func:`forward_poses`, with ``length`` (C, n), the link
            lengths U_i (m).

    Returns:
        ``pose`` (B, 10) float64, the pose of ``pred_theta``, and ``pos_err_cm``, ``pos_err_reach_pct``
        (the position error in percent of the configuration's reach, :func:`reach_m`), ``orn_err_deg``,
        ``geo_err_deg``, each (B,).
    """
    pred_pose = forward_poses(pred_theta, config_id, tables)
    target_pose = target_pose.detach().cpu().double()
    pos_err_cm = position_error_cm(pred_pose[:, :3], target_pose[:, :3])
    return {
        "pose": pred_pose,
        "pos_err_cm": pos_err_cm,
        "pos_err_reach_pct": pos_err_cm / reach_m(config_id.cpu(), tables),  # cm / m = percent
        "orn_err_deg": euler_error_deg(pred_pose[:, 3:6], target_pose[:, 3:6]),
        "geo_err_deg": geodesic_error_deg(pred_pose[:, 6:], target_pose[:, 6:]),
    }


def _angle_summary(pred_theta: Tensor, target_theta: Tensor, measures: tuple[str, ...] = ("paper", "wrapped")
                   ) -> dict[str, float]:
    pred = pred_theta.detach().cpu().double()
    target = target_theta.detach().cpu().double()
    out = {}
    if "paper" in measures:
        # loss: the training objective, the MSE of the joint angles as numbers (rad²), as the paper's Table I
        # reports it; r2 as torchmetrics computes it on the flattened angles (the module logs the same).
        out.update(loss=angle_mse(pred, target), r2=float(r2_score(pred.flatten(), target.flatten())))
    if "wrapped" in measures:
        out.update(loss_wrapped=angle_mse(pred, target, wrapped=True), r2_wrapped=angle_r2(pred, target, wrapped=True))
    return out


def _summary(pred_theta: Tensor, target_theta: Tensor, errors: dict[str, Tensor]) -> dict[str, float]:
    out = _angle_summary(pred_theta, target_theta)
    for name in ERRORS:
        out.update({f"{name}_{stat}": value for stat, value in summarize(errors[name]).items()})
    return out


def baseline_constants(train_theta: Tensor) -> tuple[Tensor, Tensor]:
    """The DE baselines fitted on the training split: the per-joint constant that is best under the paper's
    measure (the arithmetic mean) and under the wrapped one (:func:`wrapped_mean`), each (n,) radians.

    Args:
        train_theta: (N, n) joint angles of the training split, radians.
    """
    train_theta = train_theta.double()
    return train_theta.mean(0), wrapped_mean(train_theta)


def baseline_metrics(target_theta: Tensor, target_pose: Tensor, config_id: Tensor, tables: dict[str, Tensor],
                     paper: Tensor, wrapped: Tensor) -> tuple[dict[str, float], dict[str, Tensor]]:
    """The figures of a baseline that needs no model, each under its own measure.

    Args:
        target_theta: (B, n) joint angles, radians.
        target_pose, config_id, tables: see :func:`split_errors`.
        paper, wrapped: the baseline's joint angles under the paper's and the wrapped measure, (B, n) (RG: both
            theta_ref) or (n,) constants (DE: :func:`baseline_constants`).

    Returns:
        ``(figures, errors)``: ``baseline_loss``, ``baseline_r2`` (paper's measure, of ``paper``),
        ``baseline_loss_wrapped``, ``baseline_r2_wrapped`` (of ``wrapped``) and ``baseline_<error>_<stat>``, the
        pose errors of ``wrapped`` (a constant's pose is that of its angles on the circle); and those per-sample
        errors, (B,) each, keyed ``baseline_<error>``.
    """
    size = target_theta.shape[0]
    paper, wrapped = (t.double().expand(size, -1) if t.dim() == 1 else t.double() for t in (paper, wrapped))
    errors = split_errors(wrapped, target_pose, config_id, tables)
    figures = {**_angle_summary(paper, target_theta, ("paper",)), **_angle_summary(wrapped, target_theta, ("wrapped",))}
    for name in ERRORS:
        figures.update({f"{name}_{stat}": v for stat, v in summarize(errors[name]).items()})
    return ({f"baseline_{k}": v for k, v in figures.items()},
            {f"baseline_{k}": v for k, v in errors.items() if k != "pose"})


def pose_metrics(pred_theta: Tensor, target_theta: Tensor, target_pose: Tensor, config_id: Tensor,
                 tables: dict[str, Tensor]) -> dict[str, float]:
    """All metrics of one split.

    Args:
        pred_theta, target_theta: (B, n) joint angles, radians.
        target_pose: (B, 10) target poses (metres, radians, quaternion w, x, y, z).
        config_id: (B,) configuration of every sample.
        tables: per-configuration D-H rows, see :func:`forward_poses`.

    Returns:
        ``loss`` (MSE of the joint angles, rad²), ``r2`` (over all joint angles, flattened), the same under the
        wrapped measure (``loss_wrapped``, ``r2_wrapped``, :mod:`graphmatic_pl.metrics.angles`) and
        ``<error>_<stat>`` for error in :data:`ERRORS` and stat in :data:`STATS`.
    """
    return _summary(pred_theta, target_theta, split_errors(pred_theta, target_pose, config_id, tables))


def predictions_table(data: dict[str, Tensor], tables: dict[str, Tensor], rows: int = 1 << 18):
    """The rows of ``predictions.parquet`` as Arrow record batches (see ``docs/metrics.md`` for the columns).

    Args:
        data: per-sample tensors of a split: ``sample`` (B,), ``config_id`` (B,), ``target``, ``pred``,
            ``baseline``, ``baseline_wrapped`` and, in RG mode, ``ref`` (B, n) joint angles; ``pose`` (B, 10)
            target poses;
            ``pred_pose`` (B, 10) and the errors of :func:`split_errors` for ``pred`` and, prefixed
            ``baseline_``, for ``baseline_wrapped`` (the pose of a constant is that of its angles on the circle).
        tables: per-configuration D-H rows, see :func:`forward_poses`.
        rows: rows per record batch.
    """
    n = data["target"].shape[1]
    conf_row = config_rows(data["config_id"], tables)
    reach = tables["length"].double().sum(1).index_select(0, conf_row)
    for start in range(0, len(data["sample"]), rows):
        cut = slice(start, start + rows)
        cols: dict[str, Any] = {"sample": data["sample"][cut].numpy().astype(np.int64),
                                "config_id": data["config_id"][cut].numpy().astype(np.int32),
                                "reach_m": reach[cut]}
        dh = {k: tables[k].index_select(0, conf_row[cut]).numpy() for k in DH_FIELDS}
        for i in range(n):
            cols[f"theta_true_{i + 1}"] = data["target"][cut, i]
            cols[f"theta_pred_{i + 1}"] = data["pred"][cut, i]
            if "ref" in data:
                cols[f"theta_ref_{i + 1}"] = data["ref"][cut, i]
            cols[f"theta_baseline_{i + 1}"] = data["baseline"][cut, i]
            cols[f"theta_baseline_wrapped_{i + 1}"] = data["baseline_wrapped"][cut, i]
            for k in DH_FIELDS:
                cols[f"{k}_{i + 1}"] = dh[k][:, i]
        for k, name in enumerate(_POSE6):
            cols[name] = data["pose"][cut, k]
        for k, name in enumerate(_POSE6):
            cols[f"{name}_pred"] = data["pred_pose"][cut, k]
        for name in ERRORS:
            cols[name] = data[name][cut]
        for name in ERRORS:
            cols[f"baseline_{name}"] = data[f"baseline_{name}"][cut]
        arrays = {k: np.ascontiguousarray(v.double().numpy() if torch.is_tensor(v) else v) for k, v in cols.items()}
        yield pa.record_batch({k: pa.array(v) for k, v in arrays.items()})


class PoseMetrics(L.Callback):
    """Computes the metrics of every evaluated split, over the whole split, beside a baseline.

    Predictions of all batches (and, under DDP, of all ranks, without the distributed sampler's padding
    duplicates) are gathered before any metric is computed, so the numbers are those of the split, not a
    mean of per-batch or per-rank values. Joint angles are scored under the paper's measure (``loss``,
    ``r2``) and the wrapped one (``loss_wrapped``, ``r2_wrapped``, :mod:`graphmatic_pl.metrics.angles`).
    Every split is also scored for a **baseline** that needs no model, the best constant under each measure:
    in RG mode the reference ``theta_ref`` itself (under both), in DE mode the per-joint constant of the
    training split that is best under the measure (the arithmetic mean for the paper's, :func:`wrapped_mean`
    for the wrapped one; pose errors use the latter). Its figures carry the prefix ``baseline_``.

    At the end of ``test`` (and of ``predict``) it prints a table, writes ``metrics.json`` (merged with the
    file's other splits) and ``predictions.parquet`` (one row per sample, see ``docs/metrics.md``) to the
    run folder, and logs the hyperparameters with the final metrics.

    Args:
        on_early_stop: also compute the pose errors on the early-stop split during ``fit``
            (default: ``True``; R² and loss are logged by the module every epoch either way).
        every_n_epochs: compute them on the early-stop split every this many epochs, counting from the
            first, and on the last epoch (``trainer.max_epochs`` or the one-cycle horizon
            ``model.schedule_epochs``) (default: ``1``); forward kinematics of millions of samples costs
            seconds, comparable to a training epoch.
        write_predictions: write ``predictions.parquet`` after ``test`` and ``predict`` (default: ``True``).
    """

    def __init__(self, on_early_stop: bool = True, every_n_epochs: int = 1, write_predictions: bool = True) -> None:
        super().__init__()
        if every_n_epochs < 1:
            raise ValueError(f"every_n_epochs must be >= 1, got {every_n_epochs}")
        self.on_early_stop = on_early_stop
        self.every_n_epochs = every_n_epochs
        self.write_predictions = write_predictions
        self._parts: list[dict[str, Tensor]] = []
        self._baselines: dict[str, dict[str, float]] = {}  # split -> baseline figures, fixed during a fit
        self._constants: tuple[Tensor, Tensor] | None = None  # DE: the training split's best constants
        self.results: dict[str, dict[str, float]] = {}
        self.predictions: dict[str, dict[str, Tensor]] = {}

    # --- collecting -------------------------------------------------------------------------------------

    def _collect(self, pred: Tensor, batch, reference: bool) -> None:
        size = batch.num_graphs
        part = {
            "sample": batch.sample.detach(),
            "config_id": batch.config_id.detach(),
            "pred": pred.detach().float().reshape(size, -1),
            "target": batch.y.detach().reshape(size, -1),
            "pose": batch.pose.detach(),
        }
        if reference:  # RG: the reference the model was given
            part["ref"] = batch.theta_ref.detach().reshape(size, -1)
        self._parts.append(part)

    def on_validation_epoch_start(self, trainer, pl_module) -> None:
        self._parts = []

    def on_test_epoch_start(self, trainer, pl_module) -> None:
        self._parts = []

    def on_predict_epoch_start(self, trainer, pl_module) -> None:
        self._parts = []

    def _early_stop_due(self, trainer) -> bool:
        if not self.on_early_stop or trainer.sanity_checking:
            return False
        epochs = trainer.current_epoch + 1
        horizon = getattr(trainer.lightning_module, "horizon_epochs", None)  # the module decides when it ends
        last = epochs >= (trainer.max_epochs or 0) > 0 or (horizon is not None and epochs >= horizon)
        return last or trainer.current_epoch % self.every_n_epochs == 0

    def on_validation_batch_end(self, trainer, pl_module, outputs, batch, batch_idx, dataloader_idx=0) -> None:
        # Under `validate` every pass counts; under `fit` the schedule decides.
        if trainer.state.fn != "fit" or self._early_stop_due(trainer):
            self._collect(outputs, batch, _rg(trainer))

    def on_test_batch_end(self, trainer, pl_module, outputs, batch, batch_idx, dataloader_idx=0) -> None:
        self._collect(outputs, batch, _rg(trainer))

    def on_predict_batch_end(self, trainer, pl_module, outputs, batch, batch_idx, dataloader_idx=0) -> None:
        self._collect(outputs["theta"], batch, _rg(trainer))

    def _gathered(self, pl_module) -> dict[str, Tensor]:
        local = {k: torch.cat([p[k] for p in self._parts]) for k in self._parts[0]}
        self._parts = []
        if pl_module.trainer.world_size > 1:
            local = _gather_uneven(pl_module, local)
        local = {k: v.cpu() for k, v in local.items()}
        order = torch.argsort(local["sample"], stable=True)
        local = {k: v[order] for k, v in local.items()}
        first = torch.ones(len(order), dtype=torch.bool)
        first[1:] = local["sample"][1:] != local["sample"][:-1]
        return {k: v[first] for k, v in local.items()}

    # --- computing --------------------------------------------------------------------------------------

    def _baseline(self, trainer, data: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
        """The baseline's joint angles under the paper's and the wrapped measure, each (B, n)."""
        if "ref" in data:
            return data["ref"].double(), data["ref"].double()
        if self._constants is None:  # fitted once: the training split does not change
            self._constants = baseline_constants(trainer.datamodule.train_targets())
        size = len(data["sample"])
        return tuple(c.expand(size, -1) for c in self._constants)

    def _compute(self, trainer, pl_module, split: str, keep: bool) -> None:
        if not self._parts:
            return
        data = self._gathered(pl_module)
        tables = trainer.datamodule.graphs(split).chain_tables()
        errors = split_errors(data["pred"], data["pose"], data["config_id"], tables)
        metrics = _summary(data["pred"], data["target"], errors)
        baseline = self._baselines.get(split) if trainer.state.fn == "fit" else None
        if baseline is None:
            data["baseline"], data["baseline_wrapped"] = self._baseline(trainer, data)
            baseline, base_errors = baseline_metrics(data["target"], data["pose"], data["config_id"], tables,
                                                     data["baseline"], data["baseline_wrapped"])
            data.update(base_errors)
            if trainer.state.fn == "fit":
                self._baselines[split] = baseline  # the split and its baseline do not change during a fit
        metrics.update(baseline)
        metrics["samples"] = float(len(data["sample"]))
        self.results[split] = metrics
        if keep:
            data["pred_pose"] = errors.pop("pose")
            data.update(errors)
            self.predictions[split] = data
        # Every rank holds the same gathered values: no further reduction. The module logs the early-stop
        # split's loss and R² itself every epoch (early stopping monitors that loss): not logged again here.
        skip = {"samples", "loss", "r2"} if split == "early_stop" else {"samples"}
        if trainer.state.fn != "predict":  # self.log is not available in predict
            for key, value in metrics.items():
                if key not in skip:
                    pl_module.log(f"{split}/{key}", value, sync_dist=False, rank_zero_only=False)

    def on_validation_epoch_end(self, trainer, pl_module) -> None:
        if trainer.state.fn != "fit" or self._early_stop_due(trainer):
            self._compute(trainer, pl_module, "early_stop", keep=False)

    def on_test_epoch_end(self, trainer, pl_module) -> None:
        self._compute(trainer, pl_module, trainer.datamodule.hparams.test_split, keep=True)

    def on_predict_epoch_end(self, trainer, pl_module) -> None:
        self._compute(trainer, pl_module, trainer.datamodule.hparams.test_split, keep=True)

    # --- reporting --------------------------------------------------------------------------------------

    def on_test_end(self, trainer, pl_module) -> None:
        self._finish(trainer, pl_module)

    def on_predict_end(self, trainer, pl_module) -> None:
        self._finish(trainer, pl_module)

    def _finish(self, trainer, pl_module) -> None:
        split = trainer.datamodule.hparams.test_split
        metrics = self.results.get(split)
        # trainer.log_dir broadcasts from rank 0 under DDP: every rank must ask for it.
        log_dir = trainer.log_dir
        if metrics is not None and trainer.is_global_zero:
            self._report(trainer, pl_module, split, metrics, Path(log_dir) if log_dir else Path.cwd())
        self.predictions.pop(split, None)

    def _report(self, trainer, pl_module, split: str, metrics: dict[str, float], folder: Path) -> None:
        print(format_table(split, metrics, baseline=_baseline_name(trainer)))
        folder.mkdir(parents=True, exist_ok=True)
        if self.write_predictions and split in self.predictions:
            tables = trainer.datamodule.graphs(split).chain_tables()
            write_parquet(predictions_table(self.predictions[split], tables), folder / PREDICTIONS)
            print(f"predictions written to {folder / PREDICTIONS}")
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
        if trainer.state.fn == "test" and logger is not None and hasattr(logger, "log_hyperparams"):
            hparams = {**dict(pl_module.hparams), **{f"data.{k}": v for k, v in trainer.datamodule.hparams.items()}}
            logger.log_hyperparams(hparams, {f"hparam/{split}/{k}": v for k, v in metrics.items()})
        _log_figures(trainer, split, metrics)


def _rg(trainer) -> bool:
    return trainer.datamodule.hparams.mode == "rg"


def _baseline_name(trainer) -> str:
    return "theta_ref" if trainer.datamodule.hparams.mode == "rg" else "best constant of the training split"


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


def format_table(split: str, metrics: dict[str, float], baseline: str | None = None) -> str:
    """The metrics of one split as a fixed-width text table, each error with its baseline's row below."""
    lines = [f"{split}: {int(metrics.get('samples', 0)):,} samples"
             + (f"; baseline: {baseline}" if baseline and "baseline_r2" in metrics else ""),
             f"{'joint angles':<18}{'R²':>10}{'loss rad²':>12}" + (f"{'baseline R²':>14}{'loss rad²':>12}"
                                                                   if "baseline_r2" in metrics else "")]
    for label, suffix in (("paper's measure", ""), ("wrapped", "_wrapped")):
        if f"r2{suffix}" not in metrics:
            continue
        line = f"{label:<18}{metrics[f'r2{suffix}']:>10.5f}{metrics[f'loss{suffix}']:>12.5f}"
        if f"baseline_r2{suffix}" in metrics:
            line += f"{metrics[f'baseline_r2{suffix}']:>14.5f}{metrics[f'baseline_loss{suffix}']:>12.5f}"
        lines.append(line)
    lines.append(f"{'pose error':<18}" + "".join(f"{s:>10}" for s in STATS))
    for name in ERRORS:
        lines.append(f"{name:<18}" + "".join(f"{metrics[f'{name}_{s}']:>10.3f}" for s in STATS))
        if f"baseline_{name}_mean" in metrics:
            lines.append(f"{'  baseline':<18}" + "".join(f"{metrics[f'baseline_{name}_{s}']:>10.3f}" for s in STATS))
    return "\n".join(lines)


def _log_figures(trainer, split: str, metrics: dict[str, float]) -> None:
    """A bar chart of the error statistics, model beside baseline, in TensorBoard's Images tab."""
    experiment = getattr(trainer.logger, "experiment", None)
    if experiment is None or not hasattr(experiment, "add_figure"):
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stats = ("mean", "median", "p95", "max")
    x = np.arange(len(stats))
    fig, axes = plt.subplots(1, len(ERRORS), figsize=(12, 3.2))
    for ax, name in zip(axes, ERRORS):
        ax.bar(x - 0.2, [metrics[f"{name}_{s}"] for s in stats], 0.4, color="#4c72b0", label="model")
        if f"baseline_{name}_mean" in metrics:
            ax.bar(x + 0.2, [metrics[f"baseline_{name}_{s}"] for s in stats], 0.4, color="#bbbbbb",
                   label="baseline")
        ax.set_xticks(x, stats)
        ax.set_title(name)
    axes[0].legend()
    fig.suptitle(f"{split}: pose errors")
    fig.tight_layout()
    experiment.add_figure(f"{split}/pose_errors", fig, global_step=trainer.global_step)
    plt.close(fig)
