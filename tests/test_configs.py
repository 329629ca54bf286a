"""The bundled configs: every Table I row at the paper's settings, and graphs in which no two joints look alike."""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import pytest
import torch
import yaml

from graphmatic_pl.config_files import bundled_configs
from graphmatic_pl.data.graphs import ManipulatorGraphs
from graphmatic_pl.models.module import GraphMaticModule
from graphmatic_pl.paper import table1, table2
from tests.conftest import resolved_config

# The paper's Table VI ("Parameter settings used for GraphMatic") and Section IV-A, written out here.
PAPER = {"max_lr": 0.002, "batch_size": 5000, "max_epochs": 1000, "patience": 10, "message_size": 6,
         "early_stop_fraction": 0.2, "configs": 10, "validation_samples": 10_000, "ref_range_deg": 10.0}
SAMPLES = {"3": 500_000, "5": 1_000_000, "6": 2_000_000}
ROWS = sorted(table1())
SHARED = Path(__file__).resolve().parents[2] / "shared" / "paper"


def test_the_shipped_tables_are_the_papers():
    assert len(ROWS) == 20 and len(table2()) == 10
    assert table1()["DE-N-3-2-32"] == {"train_loss": 0.0887, "train_r2": 0.9743, "test_loss": 0.0762,
                                        "test_r2": 0.9782}
    assert table2()["RG-N-6-4-35"]["test_pos_cm_mean"] == 8.6
    if not SHARED.is_dir():
        pytest.skip("the paper's folder is not beside this checkout")
    for name, table in (("table1_learning.csv", table1()), ("table2_pose_errors.csv", table2())):
        with open(SHARED / name) as handle:
            rows = {r.pop("name"): {k: float(v) for k, v in r.items()} for r in csv.DictReader(handle)}
        assert rows == table


def test_every_table_one_row_has_a_config():
    assert {f"{row.lower()}.yaml" for row in ROWS} <= set(bundled_configs())


def _callbacks(config: dict, name: str) -> list[dict]:
    return [c.get("init_args", {}) for c in config["trainer"]["callbacks"] if c["class_path"].endswith(name)]


def _callback(config: dict, name: str) -> dict:
    found = _callbacks(config, name)
    assert len(found) == 1, name
    return found[0]


@pytest.mark.parametrize("row", ROWS)
def test_config_has_the_papers_settings(row):
    config = resolved_config(row.lower())
    mode, conn, dof, layers, units = row.split("-")
    data, model, trainer = config["data"], config["model"], config["trainer"]
    assert data["family"] == f"dof{dof}" and data["mode"] == mode.lower()
    assert data["connectivity"] == {"N": "neighbour", "F": "full"}[conn]
    assert model["hidden_layers"] == int(layers) and model["hidden_units"] == int(units)
    assert model["message_size"] == PAPER["message_size"] and model["max_lr"] == PAPER["max_lr"]
    # ... and that is the rate that runs: the optimizer is built at model.max_lr and has no rate of its own.
    assert "lr" not in model["optimizer"].get("init_args", {})
    assert data["batch_size"] == PAPER["batch_size"] and trainer["max_epochs"] == PAPER["max_epochs"]
    assert data["samples_per_config"] == SAMPLES[dof] and data["configs"] == PAPER["configs"]
    assert data["validation_samples"] == PAPER["validation_samples"]
    assert data["early_stop_fraction"] == PAPER["early_stop_fraction"]
    assert data["ref_range_deg"] == PAPER["ref_range_deg"]
    stop = _callback(config, "EarlyStopping")
    assert stop["patience"] == PAPER["patience"] and stop["monitor"] == "early_stop/loss" and stop["mode"] == "min"
    # One checkpoint of the best epoch by the early-stop loss, one of the last epoch written every epoch (not
    # save_last, which Lightning 2.6 writes only together with a top-k checkpoint: tests/test_checkpoints.py).
    best, last = _callbacks(config, "ModelCheckpoint")
    assert best["monitor"] == "early_stop/loss" and not best.get("save_last")
    assert last["monitor"] is None and last["filename"] == "last" and last["save_top_k"] == 1


@pytest.mark.parametrize("short", [f"{m}-{c}-{d}" for m in ("de", "rg") for c in ("n", "f") for d in (5, 6)])
def test_short_names_are_their_rows(short):
    mode, conn, dof = short.split("-")
    assert resolved_config(short) == resolved_config(f"{short}-4-35")


def _print_config(capsys, *args: str) -> dict:
    from graphmatic_pl.cli.trainer import cli_main

    with pytest.raises(SystemExit):
        cli_main(["fit", *args, "--print_config"])
    return yaml.safe_load(capsys.readouterr().out)


def test_a_reused_parser_parses_as_a_new_one(capsys, monkeypatch):
    """conftest's one_cli_parser: the one parser every in-process command of a test run reuses gives what a new
    one gives, after other command lines and after one it refused."""
    from lightning.pytorch.cli import LightningCLI

    from graphmatic_pl.cli.trainer import GraphMaticCLI, cli_main

    monkeypatch.setattr(sys, "argv", ["graphmatic_pl"])
    lines = [("--config", "rg-n-5"), ("--config", "quickstart", "--data.mode=de", "--model.hidden_units=8"),
             ("--config", "rg-n-3-2-32", "--model.lr_scheduler=null", "--config", "paper-schedule.yaml"),
             ("--config", "de-f-6-4-35",)]
    reused = [_print_config(capsys, *line) for line in lines]
    with pytest.raises(Exception, match='Parser key "data.batch_size"'):
        cli_main(["fit", "--config", "quickstart", "--data.batch_size=many", "--print_config"])
    capsys.readouterr()
    again = [_print_config(capsys, *line) for line in reversed(lines)][::-1]
    monkeypatch.setattr(GraphMaticCLI, "setup_parser", LightningCLI.setup_parser)  # a new parser each
    new = [_print_config(capsys, *line) for line in lines]
    assert reused == again == new
    assert len({yaml.safe_dump(c) for c in new}) == len(lines)


ONE_CYCLE = "graphmatic_pl.models.module.OneCycleThenHold"


def test_the_default_schedule_and_the_papers_literal_one_a_config_away(capsys, monkeypatch):
    monkeypatch.setattr(sys, "argv", ["graphmatic_pl"])
    default = resolved_config("rg-n-3-2-32")
    model = default["model"]
    # AdamW (fused) at max_lr, weight decay 0.01; one-cycle over 200 epochs, 30 % of them rising (defaults.yaml).
    assert model["optimizer"]["class_path"] == "torch.optim.AdamW"
    assert model["optimizer"]["init_args"]["weight_decay"] == 0.01 and model["optimizer"]["init_args"]["fused"] is True
    assert model["lr_scheduler"]["class_path"] == ONE_CYCLE and model["lr_scheduler"]["init_args"]["pct_start"] == 0.3
    assert model["schedule_epochs"] == 200
    literal = _print_config(capsys, "--config", "rg-n-3-2-32", "--config", "paper-schedule.yaml")
    assert literal["model"]["lr_scheduler"] == model["lr_scheduler"] and literal["model"]["schedule_epochs"] is None
    # one-cycle over all of trainer.max_epochs, the paper's 1000 epochs: 300 of them rising
    assert literal["trainer"]["max_epochs"] * literal["model"]["lr_scheduler"]["init_args"]["pct_start"] == 300
    assert {k: v for k, v in literal["model"].items() if k != "schedule_epochs"} == \
        {k: v for k, v in model.items() if k != "schedule_epochs"}
    # Whatever schedule a config before it chose, paper-schedule.yaml restores the one-cycle.
    after_constant = _print_config(capsys, "--config", "rg-n-3-2-32", "--model.lr_scheduler=null", "--config",
                                   "paper-schedule.yaml")
    assert after_constant["model"] == literal["model"]


def test_the_schedule_studys_overrides_are_its_schedules(capsys, monkeypatch):
    from studies.schedules import SCHEDULES

    monkeypatch.setattr(sys, "argv", ["graphmatic_pl"])
    default = resolved_config("rg-n-3-2-32")["model"]
    models = {name: _print_config(capsys, "--config", "rg-n-3-2-32", *overrides)["model"]
              for name, overrides in SCHEDULES.items()}
    for name, horizon in (("one_cycle_1000", None), ("one_cycle_200", 200), ("one_cycle_50", 50)):
        assert models[name] == {**default, "schedule_epochs": horizon}, name
    assert models["constant"] == {**default, "lr_scheduler": None}
    plateau = models["plateau"]["lr_scheduler"]
    assert plateau["class_path"] == "torch.optim.lr_scheduler.ReduceLROnPlateau"
    assert plateau["init_args"]["mode"] == "min" and plateau["init_args"]["factor"] == 0.5
    assert plateau["init_args"]["patience"] == 3
    assert models["plateau"]["optimizer"] == default["optimizer"] and models["plateau"]["max_lr"] == 0.002


@pytest.mark.parametrize("name", [c[: -len(".yaml")] for c in bundled_configs()])
def test_no_two_joints_look_alike(name, family_datasets):
    """With random weights every pair of joints gets different predictions: the graph tells them apart."""
    config = resolved_config(name)
    data, model = config["data"], config["model"]
    graphs = ManipulatorGraphs(family_datasets[data["family"]], "train", mode=data["mode"],
                               connectivity=data["connectivity"], edge_features=data["edge_features"])
    torch.manual_seed(0)
    module = GraphMaticModule(node_channels=graphs.num_node_features, edge_channels=graphs.num_edge_features,
                              hidden_layers=model["hidden_layers"], hidden_units=model["hidden_units"],
                              message_size=model["message_size"]).double()
    with torch.no_grad():
        batch = graphs.batch(torch.arange(len(graphs)))
        batch.x, batch.edge_attr = batch.x.double(), batch.edge_attr.double()
        pred = module(batch).reshape(batch.num_graphs, -1)
    n = pred.shape[1]
    for i in range(n):
        for k in range(i + 1, n):
            # float64: equal inputs give differences of round-off (< 1e-15), different ones far more.
            assert (pred[:, i] - pred[:, k]).abs().max() > 1e-9, (name, i + 1, k + 1)


def test_the_sender_design_fails_that_check_on_de_n_3(family_datasets):
    # The negative control of the test above: the paper's "alpha_i, l_i" read as the sender's link.
    graphs = ManipulatorGraphs(family_datasets["dof3"], "train", mode="de", connectivity="neighbour",
                               edge_features="sender")
    torch.manual_seed(0)
    module = GraphMaticModule(node_channels=7, edge_channels=2)
    with torch.no_grad():
        pred = module(graphs.batch(torch.arange(len(graphs)))).reshape(-1, 3)
    assert torch.equal(pred[:, 0], pred[:, 2])
