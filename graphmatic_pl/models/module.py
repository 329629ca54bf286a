"""The GraphMatic LightningModule: one :class:`GraphMaticConv` predicting every joint angle."""

from __future__ import annotations

import math

import lightning as L
import torch
import torch.nn.functional as F
from torch import Tensor
from torch_geometric.data import Batch
from torchmetrics.regression import R2Score

from graphmatic_pl.errors import UserInputError
from graphmatic_pl.models.conv import GraphMaticConv

__all__ = ["GraphMaticModule"]


class GraphMaticModule(L.LightningModule):
    """GraphMatic inverse kinematics: MSE on theta, AdamW, a one-cycle learning-rate schedule.

    Args:
        node_channels: node feature size; linked from the data (7 for DE, 8 for RG).
        edge_channels: edge feature size; linked from the data (2: alpha, link length).
        hidden_layers: hidden layers ``l`` of phi_e and phi_v (paper: 2 for 3 DOF, 4 for 5-6 DOF).
        hidden_units: units ``n`` per hidden layer (paper: 22, 32, 42; 35).
        message_size: size of the message vector m_ij (paper: 6).
        max_lr: peak learning rate of the one-cycle schedule (paper: 0.002).
        weight_decay: AdamW weight decay (default: 0.01, torch's default).
        pct_start: fraction of the steps spent raising the learning rate (default: 0.3, torch's default).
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
        pct_start: float = 0.3,
    ) -> None:
        super().__init__()
        self.save_hyperparameters()
        self.conv = GraphMaticConv(node_channels, edge_channels, out_channels=1, message_channels=message_size,
                                   hidden_layers=hidden_layers, hidden_units=hidden_units)
        # ModuleDict keys may not shadow Module attributes such as `train`, hence the suffix.
        self.r2 = torch.nn.ModuleDict({f"{stage}_r2": R2Score() for stage in ("train", "early_stop", "test")})

    def forward(self, batch: Batch) -> Tensor:
        """Predicted joint angles, shape (total nodes,), radians."""
        return self.conv(batch.x, batch.edge_index, batch.edge_attr).squeeze(-1)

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
        steps = self.trainer.estimated_stepping_batches
        if not math.isfinite(steps):
            raise UserInputError("trainer.max_epochs / trainer.max_steps: the one-cycle schedule needs a finite "
                                 "number of steps; set max_epochs or max_steps")
        optimizer = torch.optim.AdamW(self.parameters(), lr=self.hparams.max_lr,
                                      weight_decay=self.hparams.weight_decay)
        scheduler = torch.optim.lr_scheduler.OneCycleLR(
            optimizer, max_lr=self.hparams.max_lr, total_steps=max(int(steps), 1),
            pct_start=self.hparams.pct_start)
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": "step"}}
