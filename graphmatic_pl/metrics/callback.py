"""The callback that scores every evaluated split over the whole split: :class:`PoseMetrics`.

It gathers a split's predictions (of all batches and, under DDP, of all ranks), scores them with the pure
functions of :mod:`graphmatic_pl.metrics.summaries` and leaves the results with
:mod:`graphmatic_pl.metrics.report`. Every figure of ``metrics.json`` follows from the ``predictions.parquet``
it is written beside (the tests recompute them from it).
"""

from __future__ import annotations

from pathlib import Path

import lightning as L
import torch
from torch import Tensor

from graphmatic_pl.metrics.report import (
    format_table,
    log_figures,
    log_hyperparameters,
    write_metrics,
    write_predictions,
)
from graphmatic_pl.metrics.summaries import (
    baseline_constants,
    baseline_metrics,
    error_summary,
    predictions_table,
    split_errors,
    worse_than_reference,
)

__all__ = ["PoseMetrics"]


class PoseMetrics(L.Callback):
    """Computes the metrics of every evaluated split, over the whole split, beside a baseline.

    Predictions of all batches (and, under DDP, of all ranks, without the distributed sampler's padding
    duplicates) are gathered before any metric is computed, so the numbers are those of the split, not a
    mean of per-batch or per-rank values. Joint angles are scored under the paper's measure (``loss``,
    ``r2``) and the wrapped one (``loss_wrapped``, ``r2_wrapped``, :mod:`graphmatic_pl.metrics.angles`).
    Every split is also scored for a **baseline** that needs no model, the best constant under each measure:
    in RG mode the reference ``theta_ref`` itself (under both), in DE mode the per-joint constant of the
    training split that is best under the measure (the arithmetic mean for the paper's, :func:`wrapped_mean`
    for the wrapped one; pose errors use the latter). Its figures carry the prefix ``baseline_``. In RG mode the
    share of samples the model made worse than ``theta_ref`` is reported too (``<error>_worse_than_ref_pct``,
    :func:`~graphmatic_pl.metrics.summaries.worse_than_reference`).

    At the end of ``test`` (and of ``predict``) it prints a table, writes ``metrics.json`` (merged with the
    file's other splits) and ``predictions.parquet`` (one row per sample, see ``docs/metrics.md``) to its
    trainer's ``log_dir`` (the evaluation's folder, ``<fit>/eval/<command>-<split>/`` from the command line),
    and logs the hyperparameters with the final metrics.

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
        # split -> the baseline's figures and per-sample errors, fixed during a fit
        self._baselines: dict[str, tuple[dict[str, float], dict[str, Tensor]]] = {}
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
            self._constants = baseline_constants(trainer.datamodule.train_targets(),
                                                 trainer.datamodule.spec().family.prismatic)
        size = len(data["sample"])
        return tuple(c.expand(size, -1) for c in self._constants)

    def _compute(self, trainer, pl_module, split: str, keep: bool) -> None:
        if not self._parts:
            return
        data = self._gathered(pl_module)
        tables = trainer.datamodule.graphs(split).chain_tables()
        errors = split_errors(data["pred"], data["pose"], data["config_id"], tables)
        metrics = error_summary(data["pred"], data["target"], errors, tables.get("prismatic"))
        cached = self._baselines.get(split) if trainer.state.fn == "fit" else None
        if cached is None:
            data["baseline"], data["baseline_wrapped"] = self._baseline(trainer, data)
            baseline, base_errors = baseline_metrics(data["target"], data["pose"], data["config_id"], tables,
                                                     data["baseline"], data["baseline_wrapped"])
            data.update(base_errors)
            if trainer.state.fn == "fit":  # the split and its baseline do not change during a fit
                self._baselines[split] = baseline, base_errors
        else:
            baseline, base_errors = cached
        metrics.update(baseline)
        if "ref" in data:  # RG: the baseline is the reference the model was given
            metrics.update(worse_than_reference(errors, base_errors))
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
        if self.write_predictions and split in self.predictions:
            tables = trainer.datamodule.graphs(split).chain_tables()
            path = write_predictions(predictions_table(self.predictions[split], tables), folder)
            print(f"predictions written to {path}")
        print(f"metrics written to {write_metrics(split, metrics, folder)}")
        if trainer.state.fn == "test":
            hparams = {**dict(pl_module.hparams), **{f"data.{k}": v for k, v in trainer.datamodule.hparams.items()}}
            log_hyperparameters(trainer.logger, hparams, split, metrics)
        log_figures(trainer.logger, split, metrics, trainer.global_step)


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
