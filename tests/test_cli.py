"""The command line end to end on tiny data: fit, test, every bundled config, DDP and bad input."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from graphmatic_pl.cli import main
from graphmatic_pl.trainer_cli import bundled_configs, cli_main

TABLE_ONE = [f"{m}-{c}-3-2-{u}" for m in ("de", "rg") for c in ("n", "f") for u in (22, 32, 42)] + [
    f"{m}-{c}-{d}-4-35" for m in ("de", "rg") for c in ("n", "f") for d in (5, 6)]


@pytest.fixture(autouse=True)
def plain_argv(monkeypatch):
    # cli_main gets its arguments explicitly; pytest's own argv would make LightningCLI warn.
    monkeypatch.setattr(sys, "argv", ["graphmatic_pl"])


def tiny(tmp: Path, *extra: str) -> list[str]:
    return ["--config", "quickstart", f"--data.root={tmp / 'data'}", "--data.samples_per_config=300",
            "--data.configs=3", "--data.validation_samples=60", "--data.validation_configs=2",
            "--data.batch_size=128", "--trainer.max_epochs=2", f"--trainer.logger.init_args.save_dir={tmp / 'runs'}",
            "--trainer.enable_progress_bar=false", "--trainer.enable_model_summary=false", *extra]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("cli")
    with pytest.MonkeyPatch.context() as patch:  # module scope: the autouse fixture is not active yet
        patch.setattr(sys, "argv", ["graphmatic_pl"])
        cli_main(["fit", *tiny(tmp)])
    run = tmp / "runs" / "quickstart" / "version_0"
    return tmp, run


def test_fit_writes_checkpoints_logs_and_tests_after_fit(trained):
    tmp, run = trained
    assert (run / "checkpoints" / "last.ckpt").is_file()
    assert list((run / "checkpoints").glob("best-epoch=*.ckpt"))
    assert list(run.glob("events.out.tfevents.*")) and (run / "config.yaml").is_file()
    metrics = json.loads((run / "metrics.json").read_text())["extrapolation"]
    assert metrics["samples"] == 300
    for name in ("pos_err_cm", "orn_err_deg", "geo_err_deg"):
        assert {f"{name}_{s}" for s in ("mean", "std", "median", "p95", "max")} <= set(metrics)
    assert metrics["pos_err_cm_mean"] > 0 and -10 < metrics["r2"] <= 1


def test_tensorboard_has_curves(trained):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    _, run = trained
    tags = set()
    for events in run.glob("events.out.tfevents.*"):
        acc = EventAccumulator(str(events))
        acc.Reload()
        tags |= set(acc.Tags()["scalars"])
    assert {"train/loss_epoch", "early_stop/loss", "early_stop/r2", "train/r2", "lr-AdamW",
            "early_stop/pos_err_cm_mean"} <= tags


def test_test_takes_model_sizes_from_the_checkpoint(trained):
    tmp, run = trained
    cli = cli_main(["test", *tiny(tmp, f"--ckpt_path={run / 'checkpoints' / 'last.ckpt'}", "--model.hidden_units=8",
                                  "--trainer.logger=false", f"--trainer.default_root_dir={tmp}")])
    assert cli.model.hparams.hidden_units == 32


def test_test_on_each_split(trained, capsys):
    tmp, run = trained
    ckpt = run / "checkpoints" / "last.ckpt"
    for split in ("validation", "early_stop"):
        cli_main(["test", *tiny(tmp, f"--ckpt_path={ckpt}", f"--split={split}")])
        out = capsys.readouterr().out
        assert f"{split}:" in out and "pos_err_cm" in out
    results = json.loads((tmp / "runs" / "quickstart" / "version_2" / "metrics.json").read_text())
    assert results["early_stop"]["samples"] == round(0.2 * 600)
    results = json.loads((tmp / "runs" / "quickstart" / "version_1" / "metrics.json").read_text())
    assert results["validation"]["samples"] == 60


@pytest.mark.parametrize("name", TABLE_ONE + [f"{m}-{c}-{d}" for m in ("de", "rg") for c in ("n", "f")
                                              for d in (5, 6)] + ["quickstart"])
def test_print_config_of_every_bundled_config(name, capsys):
    with pytest.raises(SystemExit) as info:
        cli_main(["fit", "--config", name, "--print_config"])
    assert info.value.code in (0, None)
    out = capsys.readouterr().out
    assert "class_path: lightning.pytorch.callbacks.EarlyStopping" in out
    if name != "quickstart":
        mode, conn, dof = name.split("-")[:3]
        layers, units = {"3": (2, None), "5": (4, 35), "6": (4, 35)}[dof]
        assert f"mode: {mode}" in out and f"family: dof{dof}" in out and "batch_size: 5000" in out
        assert f"connectivity: {'neighbour' if conn == 'n' else 'full'}" in out
        assert f"hidden_layers: {layers}" in out and "max_epochs: 1000" in out
        expected_samples = {"3": 500000, "5": 1000000, "6": 2000000}[dof]
        assert f"samples_per_config: {expected_samples}" in out


def test_every_table_one_row_is_bundled():
    assert set(TABLE_ONE) | {"quickstart"} <= {c[:-5] for c in bundled_configs()}


def run_main(args, capsys):
    with pytest.raises(SystemExit) as info:
        main(args)
    err = capsys.readouterr().err.strip().splitlines()
    return info.value.code, err[-1] if err else ""


def test_bad_inputs(trained, capsys, tmp_path):
    tmp, run = trained
    ckpt = run / "checkpoints" / "last.ckpt"
    cases = [
        (["fit", "--config", "rg-n-7"], "unknown config 'rg-n-7'"),
        (["fit", "--config", "no/such.yaml"], "config file 'no/such.yaml' does not exist"),
        (["test", *tiny(tmp, f"--ckpt_path={ckpt}", "--split=holdout")], 'Parser key "data.test_split"'),
        (["fit", *tiny(tmp, "--data.batch_size=many")], 'Parser key "data.batch_size"'),
        (["fit", *tiny(tmp, "--model.hidden_units=2.5")], 'Parser key "model.hidden_units"'),
        (["test", *tiny(tmp, f"--ckpt_path={ckpt}", "--data.mode=de")], "trained with data.mode=rg"),
        (["test", *tiny(tmp, f"--ckpt_path={ckpt}", "--data.family=dof5")], "trained with data.family=dof3"),
        (["test", *tiny(tmp, "--ckpt_path=missing.ckpt")], "--ckpt_path 'missing.ckpt' does not exist"),
        (["fit", *tiny(tmp, "--ckpt_path=missing.ckpt")], "--ckpt_path 'missing.ckpt' does not exist"),
        (["fit", *tiny(tmp, f"--ckpt_path={ckpt}", "--data.mode=de")], "trained with data.mode=rg"),
        (["test", *tiny(tmp, "--ckpt_path=best")], "--ckpt_path best: names a checkpoint of the current fit"),
        (["fit", *tiny(tmp, "--trainer.max_epochs=-1")], "the one-cycle schedule needs a finite number"),
        (["test", *tiny(tmp, f"--ckpt_path={ckpt}", "--data.validation_samples=0", "--split=validation")],
         "split 'validation': this dataset has none"),
    ]
    bad_ckpt = tmp_path / "broken.ckpt"
    bad_ckpt.write_bytes(b"not a checkpoint")
    cases.append((["test", *tiny(tmp, f"--ckpt_path={bad_ckpt}")], "is not a readable checkpoint"))
    not_lightning = tmp_path / "tensor.ckpt"
    __import__("torch").save({"weights": 1}, not_lightning)
    cases.append((["test", *tiny(tmp, f"--ckpt_path={not_lightning}")], "is not a Lightning checkpoint"))
    for args, fragment in cases:
        code, line = run_main(args, capsys)
        assert code == 2, (args[-3:], line)
        assert line.startswith("error: ") and fragment in line, (fragment, line)


def test_ddp_runs_the_same_config_and_reports_whole_split_metrics(trained):
    tmp, run = trained
    ckpt = run / "checkpoints" / "last.ckpt"
    ddp = ["--trainer.strategy=ddp", "--trainer.devices=2", "--trainer.accelerator=cpu"]
    base = [sys.executable, "-m", "graphmatic_pl"]
    fit = subprocess.run([*base, "fit", *tiny(tmp, *ddp, "--trainer.max_epochs=1", "--test_after_fit=false",
                                              "--trainer.logger.init_args.name=ddp_fit")],
                         capture_output=True, text=True, timeout=600)
    assert fit.returncode == 0, fit.stderr[-3000:]
    assert (tmp / "runs" / "ddp_fit" / "version_0" / "checkpoints" / "last.ckpt").is_file()
    uneven = ["--data.validation_samples=61", "--data.eval_batch_size=16"]
    single = subprocess.run([*base, "test", *tiny(tmp, f"--ckpt_path={ckpt}", "--split=validation", *uneven,
                                                  "--trainer.logger.init_args.name=single")],
                            capture_output=True, text=True, timeout=600)
    assert single.returncode == 0, single.stderr[-3000:]
    # 61 samples in batches of 16 (16, 16, 16, 13) over 2 ranks: uneven shares, and the distributed sampler
    # repeats a batch to even out the count; the metrics must still be those of the 61 samples.
    multi = subprocess.run([*base, "test", *tiny(tmp, f"--ckpt_path={ckpt}", "--split=validation", *uneven,
                                                 "--trainer.logger.init_args.name=multi", *ddp)],
                           capture_output=True, text=True, timeout=600)
    assert multi.returncode == 0, multi.stderr[-3000:]
    one = json.loads((tmp / "runs" / "single" / "version_0" / "metrics.json").read_text())["validation"]
    two = json.loads((tmp / "runs" / "multi" / "version_0" / "metrics.json").read_text())["validation"]
    assert one["samples"] == two["samples"] == 61
    assert one.keys() == two.keys()
    for key in one:
        assert two[key] == pytest.approx(one[key], rel=1e-5, abs=1e-6), key
