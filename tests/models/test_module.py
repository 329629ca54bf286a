"""GraphMaticModule: the optimizer and the learning-rate schedules, stepped through a real Trainer."""

from __future__ import annotations

import contextlib
import functools
import io
import sys
from pathlib import Path

import lightning as L
import pytest
import torch
from jsonargparse import ArgumentParser

from graphmatic_pl._compat import callable_builds as _builds
from graphmatic_pl.data.datamodule import GraphMaticDataModule
from graphmatic_pl.errors import UserInputError
from graphmatic_pl.models import module as module_file
from graphmatic_pl.models.module import GraphMaticModule, OneCycleThenHold

#: The tiny dataset of these tests: 3 configurations x 100 samples, one of them extrapolation, so 2 x 100 training
#: samples, 80 % of them (160 graphs) trained on in 5 batches of 32 an epoch.
TINY = {"family": "dof3", "samples_per_config": 100, "configs": 3, "validation_samples": 0, "batch_size": 32}
STEPS_PER_EPOCH = 5


class RecordRates(L.Callback):
    def __init__(self):
        self.rates = []

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
        self.rates.append(trainer.optimizers[0].param_groups[0]["lr"])


@pytest.fixture(scope="module")
def data_root(tmp_path_factory):
    return tmp_path_factory.mktemp("module")


def fit(root, max_epochs=4, **model_args) -> tuple[list[float], L.Trainer]:
    """The learning rate of every training step, and the trainer, of a fit on :data:`TINY`."""
    data = GraphMaticDataModule(root=str(root), **TINY)
    torch.manual_seed(0)  # the same weights (and plateau decisions) whichever tests ran before
    model = GraphMaticModule(node_channels=8, edge_channels=data.num_edge_features, hidden_units=8, **model_args)
    record = RecordRates()
    trainer = L.Trainer(max_epochs=max_epochs, callbacks=[record], logger=False, enable_checkpointing=False,
                        enable_progress_bar=False, enable_model_summary=False, num_sanity_val_steps=0)
    trainer.fit(model, datamodule=data)
    return record.rates, trainer


def rates(root, max_epochs=4, **model_args) -> list[float]:
    r, trainer = fit(root, max_epochs, **model_args)
    assert isinstance(trainer.optimizers[0], torch.optim.AdamW)  # the plain-Python default
    return r


@pytest.mark.slow
def test_one_cycle_over_max_epochs_peaks_at_max_lr(data_root):
    r = rates(data_root, max_lr=0.002)
    assert len(r) == 20
    peak = max(range(20), key=r.__getitem__)
    # torch's OneCycleLR: starts at max_lr / 25, peaks at max_lr after 30 % of the steps, ends near 0.
    assert r[0] == pytest.approx(0.002 / 25) and r[peak] == pytest.approx(0.002, rel=0.02)
    assert peak in (5, 6) and r[-1] < 0.002 / 25


def test_one_cycle_over_a_shorter_horizon_ends_training_there(data_root):
    r, trainer = fit(data_root, max_lr=0.002, schedule_epochs=2)  # 10 steps of one-cycle; max_epochs is 4
    assert len(r) == 10 and max(r) == pytest.approx(0.002, rel=0.05) and max(range(10), key=r.__getitem__) in (2, 3)
    assert r[-1] < 0.002 / 25
    assert trainer.lightning_module.horizon_epochs == 2 and trainer.current_epoch == 2


@pytest.mark.slow
def test_constant_and_plateau(data_root):
    r, trainer = fit(data_root, lr_scheduler=None, schedule_epochs=2)  # no schedule: no horizon either
    assert r == [0.002] * 20 and trainer.lightning_module.horizon_epochs is None and not trainer.lr_scheduler_configs
    # A rate of 1 makes the early-stop loss jump about, so with patience 0 it is halved at least once.
    plateau = functools.partial(torch.optim.lr_scheduler.ReduceLROnPlateau, factor=0.5, patience=0)
    r, trainer = fit(data_root, max_epochs=6, lr_scheduler=plateau, max_lr=1.0, schedule_epochs=2)
    assert r[0] == 1.0 and r[:5] == [1.0] * 5 and min(r) < 1.0 and len(r) == 30
    assert set(r) <= {0.5 ** k for k in range(7)} and r == sorted(r, reverse=True)
    (config,) = trainer.lr_scheduler_configs
    assert config.monitor == "early_stop/loss" and config.interval == "epoch"


def test_injected_sgd_runs_at_max_lr(data_root):
    r, trainer = fit(data_root, max_epochs=1, max_lr=0.05, lr_scheduler=None,
                     optimizer=functools.partial(torch.optim.SGD, momentum=0.9))
    (optimizer,) = trainer.optimizers
    assert type(optimizer) is torch.optim.SGD and optimizer.defaults["momentum"] == 0.9 and r == [0.05] * 5


def test_held_one_cycle_peaks_at_the_optimizers_rate_and_never_raises():
    p = torch.nn.Parameter(torch.zeros(1))
    opt = torch.optim.AdamW([p], lr=0.01)
    sched = OneCycleThenHold(opt, total_steps=5)
    assert opt.param_groups[0]["lr"] == pytest.approx(0.01 / 25) and opt.param_groups[0]["max_lr"] == 0.01
    for _ in range(12):
        opt.step()
        sched.step()
    assert opt.param_groups[0]["lr"] == pytest.approx(0.01 / 25 / 1e4)
    again = OneCycleThenHold(torch.optim.AdamW([p], lr=0.01), total_steps=5)
    again.load_state_dict(sched.state_dict())
    assert again.last_epoch == sched.last_epoch == 4


def test_one_cycle_is_recognised_however_it_is_given():
    """The horizon and ``total_steps`` depend on recognising a one-cycle factory; jsonargparse's form included."""
    parser = ArgumentParser(exit_on_error=False)
    parser.add_class_arguments(GraphMaticModule, "model")
    parsed = {}
    for name, spec in (("one_cycle", {"class_path": "graphmatic_pl.models.module.OneCycleThenHold",
                                      "init_args": {"pct_start": 0.4}}),
                       ("plateau", {"class_path": "torch.optim.lr_scheduler.ReduceLROnPlateau"})):
        parsed[name] = parser.instantiate(parser.parse_object({"model": {"lr_scheduler": spec}})).model.lr_scheduler
    for factory in (parsed["one_cycle"], OneCycleThenHold, module_file.one_cycle,
                    functools.partial(torch.optim.lr_scheduler.OneCycleLR, max_lr=0.1)):
        assert _builds(factory, torch.optim.lr_scheduler.OneCycleLR), factory
        assert GraphMaticModule(lr_scheduler=factory, schedule_epochs=7).horizon_epochs == 7
    for factory in (parsed["plateau"], None, torch.optim.lr_scheduler.StepLR, module_file.adamw):
        assert not _builds(factory, torch.optim.lr_scheduler.OneCycleLR), factory
        assert GraphMaticModule(lr_scheduler=factory, schedule_epochs=7).horizon_epochs is None
    assert GraphMaticModule(schedule_epochs=None).horizon_epochs is None  # the fit's own limit ends it


# --- through the command line: what configs/defaults.yaml and a user's overrides build ---------------------------

def cli(command: str, data_root: Path, runs: Path, name: str, *extra: str):
    """``cli_main`` on :data:`TINY` with ``configs/defaults.yaml``, logging to ``runs/name``."""
    from graphmatic_pl.cli.trainer import cli_main

    args = [command, f"--data.root={data_root}", *(f"--data.{k}={v}" for k, v in TINY.items()),
            f"--trainer.logger.init_args.save_dir={runs}", f"--trainer.logger.init_args.name={name}",
            "--trainer.enable_progress_bar=false", "--trainer.enable_model_summary=false", *extra]
    with contextlib.redirect_stdout(io.StringIO()):
        return cli_main(args)


def hyperparameters(runs: Path, name: str) -> dict:
    checkpoint = runs / name / "version_0" / "checkpoints" / "last.ckpt"
    return torch.load(checkpoint, map_location="cpu", weights_only=True)["hyper_parameters"]


def test_the_default_config_is_fused_adamw_at_the_papers_rate_and_one_cycle_over_the_horizon(data_root, tmp_path,
                                                                                             monkeypatch):
    monkeypatch.setattr(sys, "argv", ["graphmatic_pl"])
    run = cli("fit", data_root, tmp_path, "defaults", "--trainer.max_epochs=1")
    (optimizer,) = run.trainer.optimizers
    assert type(optimizer) is torch.optim.AdamW
    assert optimizer.defaults["lr"] == 0.002 and optimizer.defaults["weight_decay"] == 0.01
    assert optimizer.defaults["fused"] is True
    (config,) = run.trainer.lr_scheduler_configs
    assert type(config.scheduler) is OneCycleThenHold and config.interval == "step"
    # defaults.yaml's horizon, 200 epochs, of the 5 steps an epoch of TINY takes: 1000 steps, peaking at 0.002
    assert config.scheduler.total_steps == 200 * STEPS_PER_EPOCH == 1000
    assert optimizer.param_groups[0]["max_lr"] == 0.002
    assert run.model.horizon_epochs == 200
    # The checkpoint records what ran: the optimizer and the schedule as the config gave them.
    saved = hyperparameters(tmp_path, "defaults")
    assert saved["max_lr"] == 0.002 and saved["schedule_epochs"] == 200
    assert saved["optimizer"]["class_path"] == "torch.optim.AdamW"
    assert saved["optimizer"]["init_args"]["weight_decay"] == 0.01 and saved["optimizer"]["init_args"]["fused"]
    assert saved["lr_scheduler"]["class_path"] == "graphmatic_pl.models.module.OneCycleThenHold"


def test_an_optimizer_from_the_command_line_runs_is_recorded_and_tests_from_its_checkpoint(data_root, tmp_path,
                                                                                           monkeypatch):
    monkeypatch.setattr(sys, "argv", ["graphmatic_pl"])
    run = cli("fit", data_root, tmp_path, "sgd", "--trainer.max_epochs=1", "--model.optimizer=SGD",
              "--model.optimizer.momentum=0.9", "--model.max_lr=0.01", "--model.lr_scheduler=null")
    (optimizer,) = run.trainer.optimizers
    assert type(optimizer) is torch.optim.SGD and not run.trainer.lr_scheduler_configs
    assert optimizer.param_groups[0]["lr"] == 0.01 and optimizer.param_groups[0]["momentum"] == 0.9
    saved = hyperparameters(tmp_path, "sgd")
    assert saved["optimizer"]["class_path"] == "torch.optim.SGD" and saved["optimizer"]["init_args"]["momentum"] == 0.9
    assert saved["lr_scheduler"] is None and saved["max_lr"] == 0.01
    # test takes the model's settings from the checkpoint (LightningCLI), the injected optimizer among them.
    checkpoint = tmp_path / "sgd" / "version_0" / "checkpoints" / "last.ckpt"
    tested = cli("test", data_root, tmp_path, "sgd-test", f"--ckpt_path={checkpoint}")
    assert tested.model.hparams.optimizer["class_path"] == "torch.optim.SGD" and tested.model.hparams.max_lr == 0.01
    assert tested.model.lr_scheduler is None and tested.trainer.callback_metrics["test/loss"] > 0


@pytest.mark.parametrize(("args", "fragment"), [({"schedule_epochs": 0}, "model.schedule_epochs"),
                                                ({"max_lr": 0.0}, "model.max_lr"),
                                                ({"message_precision": "16"}, "model.message_precision")])
def test_bad_settings(args, fragment):
    with pytest.raises(UserInputError, match=fragment):
        GraphMaticModule(**args)


@pytest.mark.slow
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


def test_a_message_blind_to_the_pose_does_not_change_with_it():
    from graphmatic_pl.errors import UserInputError

    args = dict(node_channels=13, edge_channels=4, message_size=3, target="sincos", hidden_units=16)
    module = GraphMaticModule(**args, message_pose=False, pose_channels=12)
    torch.manual_seed(0)
    inputs = torch.randn(7, 2 * 13 + 4)
    moved = inputs.clone()
    moved[:, :12], moved[:, 13:25] = torch.randn(7, 12), torch.randn(7, 12)  # both ends' poses
    phi_e = module.conv.phi_e
    assert torch.equal(phi_e(inputs), phi_e(moved))
    moved[:, 12] += 1.0  # theta_off of the sender: seen
    assert not torch.allclose(phi_e(inputs), phi_e(moved))
    # training keeps the mask: the optimizer moves the unmasked weights only
    optimizer = torch.optim.AdamW(module.parameters(), lr=0.1, weight_decay=0.01)
    phi_e(inputs).square().sum().backward()
    optimizer.step()
    assert torch.equal(phi_e.lins[0].weight[:, :12], torch.zeros(16, 12))
    # the state dict holds the parameter, not the masked copy PyG's Linear would add; both forms load
    state = module.state_dict()
    assert "conv.phi_e.lins.0.weight" not in state
    again = GraphMaticModule(**args, message_pose=False, pose_channels=12)
    again.load_state_dict(state)
    again.load_state_dict({**state, "conv.phi_e.lins.0.weight": phi_e.lins[0].weight.detach()})
    assert torch.equal(again.conv.phi_e(inputs), phi_e(inputs))
    with pytest.raises(UserInputError, match="model.pose_channels"):
        GraphMaticModule(**args, message_pose=False)


def test_messages_linear_in_the_lengths_are_wired_and_refused_without_their_columns():
    from graphmatic_pl.data.datamodule import GraphMaticDataModule
    from graphmatic_pl.errors import UserInputError

    args = dict(node_channels=13, edge_channels=4, message_size=3, target="sincos", hidden_units=16)
    module = GraphMaticModule(**args, message_lengths="linear", length_columns=[1, 3], message_pose=False,
                              pose_channels=12)
    assert module.conv.length_columns == [1, 3] and module.conv.phi_e.lins[-1].out_channels == 6
    weight = module.conv.phi_e.lins[0].weight
    assert torch.equal(weight[:, [26 + 1, 26 + 3]], torch.zeros(16, 2))  # the lengths
    assert torch.equal(weight[:, :12], torch.zeros(16, 12))  # the pose
    assert GraphMaticModule(**args).conv.length_columns is None  # the paper's: off by default
    # the data say which edge columns hold the lengths: [alpha_i, U_i, alpha_j, U_j], [alpha_i, U_i, hop]
    assert GraphMaticDataModule(edge_features="pair").edge_length_columns == [1, 3]
    assert GraphMaticDataModule(edge_features="sender_hop").edge_length_columns == [1]
    with pytest.raises(UserInputError, match="model.length_columns"):
        GraphMaticModule(**args, message_lengths="linear")
    with pytest.raises(UserInputError, match="model.length_columns"):
        GraphMaticModule(**args, message_lengths="linear", length_columns=[4])
    with pytest.raises(UserInputError, match="model.message_lengths 'quadratic'"):
        GraphMaticModule(**args, message_lengths="quadratic")


def test_a_checkpoint_holding_one_mask_per_call_loads_with_them_multiplied():
    """Before the masks were merged, a layer shared by two message rounds with message_pose false got one mask per
    round's call (``...weight.0.mask`` and ``...weight.1.mask``); such a state dict loads into today's one mask."""
    args = dict(node_channels=13, edge_channels=4, message_size=3, hidden_units=8, message_pose=False,
                pose_channels=12, message_rounds=2)
    torch.manual_seed(0)
    module = GraphMaticModule(**args)
    state = module.state_dict()
    key = "conv.phi_e.lins.0.parametrizations.weight"
    assert [k for k in state if k.endswith(".mask")] == [f"{key}.0.mask"]
    old = {**state, f"{key}.1.mask": state[f"{key}.0.mask"].clone()}  # the second call's mask, the same columns
    torch.manual_seed(1)
    again = GraphMaticModule(**args)
    assert not again.load_state_dict(old).unexpected_keys
    x = torch.randn(7, 2 * (13 + 8) + 4)
    assert torch.equal(again.conv.phi_e(x), module.conv.phi_e(x))
