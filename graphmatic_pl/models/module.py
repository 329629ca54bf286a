"""The GraphMatic LightningModule: one :class:`GraphMaticConv` predicting every joint angle."""

from __future__ import annotations

import math
from typing import Literal

import lightning as L
import torch
import torch.nn.functional as F
from lightning.pytorch.trainer.states import TrainerFn
from torch import Tensor
from torch_geometric.data import Batch
from torchmetrics.regression import R2Score

from graphmatic_pl.errors import UserInputError
from graphmatic_pl.models.conv import GEMMS, GraphMaticConv

__all__ = ["GraphMaticModule", "cpu_has_native_bf16"]


#: Learning-rate schedules by name (``docs/training.md`` compares them).
LR_SCHEDULES = ("one_cycle", "constant", "plateau")
#: Values of ``model.message_precision``.
MESSAGE_PRECISIONS = ("auto", "32", "bf16")


def cpu_has_native_bf16() -> bool:
    """Whether this CPU computes bfloat16 products natively: AVX-512 BF16 or AMX tiles (torch's cpuinfo probes).
    Elsewhere bfloat16 is emulated, so ``message_precision="auto"`` uses bfloat16 only then."""
    return bool(torch.backends.mkldnn.is_available()
                and (torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported()))


class _OneCycleThenHold(torch.optim.lr_scheduler.OneCycleLR):
    """``OneCycleLR`` that holds its final rate once its ``total_steps`` are done, instead of raising.

    The module ends training at the horizon (``schedule_epochs``); the hold covers the steps Lightning
    still takes after that decision (the rest of the epoch under ``max_steps``, a validation-only resume).
    """

    def step(self, epoch: int | None = None) -> None:
        # The last phase ends at step total_steps - 1; torch extrapolates its cosine beyond, then raises.
        if self.last_epoch < self.total_steps - 1:
            super().step()


class GraphMaticModule(L.LightningModule):
    """GraphMatic inverse kinematics: MSE on theta, AdamW at a peak rate of ``max_lr``, and a schedule.

    Args:
        node_channels: node feature size; linked from the data (7 for DE, 8 for RG).
        edge_channels: edge feature size; linked from the data (``data.edge_features``).
        hidden_layers: hidden layers ``l`` of phi_e and phi_v (paper: 2 for 3 DOF, 4 for 5-6 DOF).
        hidden_units: units ``n`` per hidden layer (paper: 22, 32, 42; 35).
        message_size: size of the message vector m_ij (paper: 6).
        max_lr: the peak (``one_cycle``), constant (``constant``) or initial (``plateau``) learning rate
            (paper: "max. learning rate 0.002").
        weight_decay: AdamW weight decay (default: 0.01, torch's default).
        lr_schedule: ``one_cycle`` (torch's ``OneCycleLR``, stepped every batch), ``constant`` or
            ``plateau`` (``ReduceLROnPlateau`` on the early-stop loss) (default: ``one_cycle``).
        schedule_epochs: the one-cycle horizon in epochs; training ends with it, as it does at
            ``trainer.max_epochs`` (default: ``None``, ``trainer.max_epochs``).
        pct_start: fraction of the one-cycle horizon spent raising the rate (default: 0.3, torch's default).
        plateau_factor, plateau_patience: ``ReduceLROnPlateau``'s ``factor`` and ``patience`` (epochs)
            (default: 0.5 and 3).
        compile: run the layer's fast path through ``torch.compile`` (the layer, not this module: compiling
            a LightningModule breaks ``self.log``) (default: ``False``; ``docs/performance.md`` measures it).
        message_precision: ``"auto"``, ``"32"`` or ``"bf16"``: the dtype of phi_e's hidden layers on the fast
            path; phi_v always runs in float32. ``"auto"`` is ``"bf16"`` when training on a CPU with native
            bfloat16 products (AVX-512 BF16 or AMX, :func:`cpu_has_native_bf16`) and ``"32"`` elsewhere, GPUs
            included, where it is not measured yet (default: ``"auto"``; ``docs/training.md`` compares the
            learned models, ``docs/performance.md`` the speed).
        gemm: ``"onednn"`` or ``"aten"``: what computes the fast path's float32 products
            (:data:`graphmatic_pl.models.conv.GEMMS`; default: ``"onednn"``).

    Batches cut by :meth:`ManipulatorGraphs.batch` carry their graphs' common ``edge_template`` and run
    through :meth:`GraphMaticConv.forward_uniform`; any other batch through PyG's ``propagate``. Both
    compute the same function (the tests check it).
    """

    def __init__(
        self,
        node_channels: int = 8,
        edge_channels: int = 2,
        hidden_layers: int = 2,
        hidden_units: int = 32,
        message_size: int = 6,
        max_lr: float = 0.002,
        weight_decay: float = 0.01,
        lr_schedule: Literal["one_cycle", "constant", "plateau"] = "one_cycle",
        schedule_epochs: int | None = None,
        pct_start: float = 0.3,
        plateau_factor: float = 0.5,
        plateau_patience: int = 3,
        compile: bool = False,
        message_precision: Literal["auto", "32", "bf16"] = "auto",
        gemm: Literal["onednn", "aten"] = "onednn",
    ) -> None:
        super().__init__()
        if message_precision not in MESSAGE_PRECISIONS:
            raise UserInputError(f"model.message_precision '{message_precision}': expected one of "
                                 f"{', '.join(MESSAGE_PRECISIONS)}")
        if lr_schedule not in LR_SCHEDULES:
            raise UserInputError(f"model.lr_schedule '{lr_schedule}': expected one of {', '.join(LR_SCHEDULES)}")
        if schedule_epochs is not None and schedule_epochs < 1:
            raise UserInputError(f"model.schedule_epochs {schedule_epochs}: expected >= 1 or null")
        if max_lr <= 0:
            raise UserInputError(f"model.max_lr {max_lr}: expected a learning rate > 0")
        if gemm not in GEMMS:
            raise UserInputError(f"model.gemm '{gemm}': expected one of {', '.join(GEMMS)}")
        self.save_hyperparameters()
        self.conv = GraphMaticConv(node_channels, edge_channels, out_channels=1, message_channels=message_size,
                                   hidden_layers=hidden_layers, hidden_units=hidden_units)
        self.set_message_precision(torch.device("cpu"))
        self.conv.gemm = gemm
        # ModuleDict keys may not shadow Module attributes such as `train`, hence the suffix.
        self.r2 = torch.nn.ModuleDict({f"{stage}_r2": R2Score() for stage in ("train", "early_stop", "test")})
        self._uniform = None

    def set_message_precision(self, device: torch.device) -> str:
        """Resolve ``message_precision`` for training on ``device`` and set phi_e's dtype; returns ``"32"`` or
        ``"bf16"``."""
        precision = self.hparams.message_precision
        if precision == "auto":
            precision = "bf16" if device.type == "cpu" and cpu_has_native_bf16() else "32"
        self.conv.message_dtype = torch.bfloat16 if precision == "bf16" else None
        self._precision_device = device.type
        return precision

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        # Validate, test and predict restore only the weights: the callbacks' states (early stopping, the
        # checkpoint of the fit's own folder) belong to training, and Lightning warns when it restores a
        # ModelCheckpoint into an evaluation's folder. This hook runs before Lightning restores callbacks.
        if self._trainer is not None and self.trainer.state.fn != TrainerFn.FITTING:
            checkpoint.pop("callbacks", None)

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        # "auto" is saved as given; what it resolved to on the training device is kept beside it.
        checkpoint["message_precision_used"] = "bf16" if self.conv.message_dtype == torch.bfloat16 else "32"

    def forward(self, batch: Batch) -> Tensor:
        """Predicted joint angles, shape (total nodes,), radians."""
        if self.hparams.message_precision == "auto" and batch.x.device.type != self._precision_device:
            self.set_message_precision(batch.x.device)  # resolved for the device the model runs on
        template = getattr(batch, "edge_template", None)
        if template is None:
            return self.conv(batch.x, batch.edge_index, batch.edge_attr).squeeze(-1)
        if self._uniform is None:
            # Static shapes: one graph per batch size (full, last and evaluation batches, a handful); inductor
            # fails on the oneDNN products with symbolic sizes (torch 2.13).
            self._uniform = (torch.compile(self.conv.forward_uniform, dynamic=False) if self.hparams.compile
                             else self.conv.forward_uniform)
        size = batch.num_graphs
        x = batch.x.reshape(size, -1, batch.x.shape[-1])
        edge_attr = batch.edge_attr.reshape(size, template.shape[1], -1)
        return self._uniform(x, edge_attr, template).reshape(-1)

    def _step(self, batch: Batch, stage: str) -> tuple[Tensor, Tensor]:
        pred = self(batch)
        loss = F.mse_loss(pred, batch.y)
        metric = self.r2[f"{stage}_r2"]
        metric.update(pred.detach(), batch.y)
        on_step = stage == "train"
        self.log(f"{stage}/loss", loss, on_step=on_step, on_epoch=True, prog_bar=True, batch_size=batch.num_graphs,
                 sync_dist=not on_step)
        self.log(f"{stage}/r2", metric, on_step=False, on_epoch=True, batch_size=batch.num_graphs)
        return loss, pred

    def training_step(self, batch: Batch, batch_idx: int) -> Tensor:
        return self._step(batch, "train")[0]

    def on_train_epoch_end(self) -> None:
        # The one-cycle schedule has run its course: its final rate (max_lr / 25 / 1e4) learns nothing more, and
        # early stopping without min_delta would count its last tiny improvements for hundreds of epochs.
        h = self.hparams
        horizon = h.schedule_epochs if h.lr_schedule == "one_cycle" else None
        if horizon is not None and self.current_epoch + 1 >= horizon:
            self.trainer.should_stop = True

    def validation_step(self, batch: Batch, batch_idx: int) -> Tensor:
        # Lightning's validation loop runs on the early-stop split (the paper's 20 % of training data).
        return self._step(batch, "early_stop")[1]

    def test_step(self, batch: Batch, batch_idx: int) -> Tensor:
        return self._step(batch, "test")[1]

    def predict_step(self, batch: Batch, batch_idx: int) -> dict[str, Tensor]:
        pred = self(batch)
        return {"sample": batch.sample, "config_id": batch.config_id,
                "theta": pred.reshape(batch.num_graphs, -1)}

    def configure_optimizers(self):
        h = self.hparams
        # fused: one kernel per parameter instead of a dozen small ops (the same update rule).
        optimizer = torch.optim.AdamW(self.parameters(), lr=h.max_lr, weight_decay=h.weight_decay,
                                      fused=self._fusable())
        if h.lr_schedule == "constant":
            return optimizer
        if h.lr_schedule == "plateau":
            scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(optimizer, mode="min", factor=h.plateau_factor,
                                                                   patience=h.plateau_patience)
            return {"optimizer": optimizer,
                    "lr_scheduler": {"scheduler": scheduler, "interval": "epoch", "monitor": "early_stop/loss"}}
        if h.schedule_epochs is not None:
            steps = h.schedule_epochs * self._steps_per_epoch()
        else:
            steps = self.trainer.estimated_stepping_batches
            if not math.isfinite(steps):
                raise UserInputError("trainer.max_epochs / trainer.max_steps: the one-cycle schedule needs a finite "
                                     "number of steps; set max_epochs, max_steps or model.schedule_epochs")
        scheduler = _OneCycleThenHold(optimizer, max_lr=h.max_lr, total_steps=max(int(steps), 1),
                                      pct_start=h.pct_start)
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": "step"}}

    def _fusable(self) -> bool:
        return all(p.device.type in ("cpu", "cuda") and p.dtype in (torch.float32, torch.float64)
                   for p in self.parameters())

    def _steps_per_epoch(self) -> int:
        """Optimizer steps of one training epoch on this rank."""
        trainer = self.trainer
        if trainer.train_dataloader is None:
            trainer.fit_loop.setup_data()  # what estimated_stepping_batches does to count batches
        return max(1, math.ceil(trainer.num_training_batches / trainer.accumulate_grad_batches))
