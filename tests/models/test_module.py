"""GraphMaticModule: the optimizer and the learning-rate schedules, stepped through a real Trainer."""

from __future__ import annotations

from pathlib import Path

import lightning as L
import pytest
import torch

from graphmatic_pl.data.datamodule import GraphMaticDataModule
from graphmatic_pl.errors import UserInputError
from graphmatic_pl.models import module as module_file
from graphmatic_pl.models.module import GraphMaticModule, _OneCycleThenHold


class RecordRates(L.Callback):
    def __init__(self):
        self.rates = []

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
        self.rates.append(trainer.optimizers[0].param_groups[0]["lr"])


@pytest.fixture(scope="module")
def data_root(tmp_path_factory):
    return tmp_path_factory.mktemp("module")


def rates(root, max_epochs=4, **model_args):
    # 3 configurations x 100 samples: 2 training ones, 160 training graphs, 5 batches of 32 an epoch.
    data = GraphMaticDataModule(family="dof3", root=str(root), samples_per_config=100, configs=3,
                                validation_samples=0, batch_size=32)
    model = GraphMaticModule(node_channels=8, edge_channels=data.num_edge_features, hidden_units=8, **model_args)
    record = RecordRates()
    trainer = L.Trainer(max_epochs=max_epochs, callbacks=[record], logger=False, enable_checkpointing=False,
                        enable_progress_bar=False, enable_model_summary=False, num_sanity_val_steps=0)
    trainer.fit(model, datamodule=data)
    assert isinstance(trainer.optimizers[0], torch.optim.AdamW)  # the paper's optimizer
    return record.rates


def test_one_cycle_over_max_epochs_peaks_at_max_lr(data_root):
    r = rates(data_root, max_lr=0.002)
    assert len(r) == 20
    peak = max(range(20), key=r.__getitem__)
    # torch's OneCycleLR: starts at max_lr / 25, peaks at max_lr after 30 % of the steps, ends near 0.
    assert r[0] == pytest.approx(0.002 / 25) and r[peak] == pytest.approx(0.002, rel=0.02)
    assert peak in (5, 6) and r[-1] < 0.002 / 25


def test_one_cycle_over_a_shorter_horizon_ends_training_there(data_root):
    r = rates(data_root, max_lr=0.002, schedule_epochs=2)  # 10 steps of one-cycle; max_epochs is 4
    assert len(r) == 10 and max(r) == pytest.approx(0.002, rel=0.05) and max(range(10), key=r.__getitem__) in (2, 3)
    assert r[-1] < 0.002 / 25


def test_constant_and_plateau(data_root):
    assert rates(data_root, lr_schedule="constant") == [0.002] * 20
    # A rate of 1 makes the early-stop loss jump about, so with patience 0 it is halved at least once.
    r = rates(data_root, max_epochs=6, lr_schedule="plateau", plateau_patience=0, plateau_factor=0.5, max_lr=1.0)
    assert r[0] == 1.0 and r[:5] == [1.0] * 5 and min(r) < 1.0
    assert set(r) <= {0.5 ** k for k in range(7)} and r == sorted(r, reverse=True)


def test_held_one_cycle_never_raises():
    p = torch.nn.Parameter(torch.zeros(1))
    opt = torch.optim.AdamW([p], lr=0.01)
    sched = _OneCycleThenHold(opt, max_lr=0.01, total_steps=5)
    for _ in range(12):
        opt.step()
        sched.step()
    assert opt.param_groups[0]["lr"] == pytest.approx(0.01 / 25 / 1e4)
    again = _OneCycleThenHold(torch.optim.AdamW([p], lr=0.01), max_lr=0.01, total_steps=5)
    again.load_state_dict(sched.state_dict())
    assert again.last_epoch == sched.last_epoch == 4


@pytest.mark.parametrize(("args", "fragment"), [({"lr_schedule": "cosine"}, "model.lr_schedule"),
                                                ({"schedule_epochs": 0}, "model.schedule_epochs"),
                                                ({"max_lr": 0.0}, "model.max_lr"),
                                                ({"message_precision": "16"}, "model.message_precision")])
def test_bad_settings(args, fragment):
    with pytest.raises(UserInputError, match=fragment):
        GraphMaticModule(**args)


def test_compiled_fast_path_computes_the_same():
    from torch_geometric.data import Batch, Data

    from graphmatic_pl.data.graphs import edge_template

    torch.manual_seed(0)
    template = edge_template(3, "full")
    graphs = [Data(x=torch.randn(3, 8), edge_index=template, edge_attr=torch.randn(6, 4)) for _ in range(16)]
    batch = Batch.from_data_list(graphs)
    batch.edge_template = template
    # float32 messages: the comparison is of compiled against eager, not of precisions
    eager = GraphMaticModule(node_channels=8, edge_channels=4, hidden_units=8, message_precision="32")
    compiled = GraphMaticModule(node_channels=8, edge_channels=4, hidden_units=8, compile=True,
                                message_precision="32")
    compiled.load_state_dict(eager.state_dict())
    torch.testing.assert_close(compiled(batch), eager(batch), rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("native", [True, False])
def test_auto_message_precision_is_bf16_only_on_cpus_with_native_bf16(monkeypatch, native):
    from torch_geometric.data import Batch, Data

    from graphmatic_pl.data.graphs import edge_template

    monkeypatch.setattr(module_file, "cpu_has_native_bf16", lambda: native)
    auto = GraphMaticModule()
    assert auto.hparams.message_precision == "auto"
    assert auto.conv.message_dtype == (torch.bfloat16 if native else None)
    assert auto.set_message_precision(torch.device("cpu")) == ("bf16" if native else "32")
    # A module moved to another device resolves "auto" again on its first batch there.
    auto._precision_device = "meta"
    auto.conv.message_dtype = None
    template = edge_template(3, "neighbour")
    batch = Batch.from_data_list([Data(x=torch.randn(3, 8), edge_index=template, edge_attr=torch.randn(4, 2))])
    batch.edge_template = template
    assert auto(batch).shape == (3,)
    assert auto._precision_device == "cpu" and auto.conv.message_dtype == (torch.bfloat16 if native else None)
    # On a GPU "auto" is float32 (not measured there); explicit settings hold on every device.
    assert auto.set_message_precision(torch.device("cuda")) == "32" and auto.conv.message_dtype is None
    for explicit, dtype in (("32", None), ("bf16", torch.bfloat16)):
        module = GraphMaticModule(message_precision=explicit)
        assert module.set_message_precision(torch.device("cuda")) == explicit
        assert module.conv.message_dtype == dtype


def test_native_bf16_is_what_the_cpu_reports():
    cpuinfo = Path("/proc/cpuinfo")
    if not cpuinfo.is_file():
        pytest.skip("no /proc/cpuinfo")
    flags = set(cpuinfo.read_text().split())
    assert module_file.cpu_has_native_bf16() == bool({"avx512_bf16", "amx_tile"} & flags)
