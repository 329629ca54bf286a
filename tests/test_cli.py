"""The command line end to end on tiny data: fit, test, predict, checkpoint lookup, resume, DDP and bad input."""

import contextlib
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from graphmatic_pl.cli.trainer import cli_main
from graphmatic_pl.run_folder import best_checkpoint
from tests.closed_form import dof3_pose, rotation_angle_deg, rpy_matrix
from tests.conftest import run_main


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
def trained_fit(tmp_path_factory) -> dict:
    """One tiny quickstart fit (it tests after fitting): its folders, what it printed and when it ran."""
    tmp = tmp_path_factory.mktemp("cli")
    out = io.StringIO()
    with pytest.MonkeyPatch.context() as patch:  # module scope: the autouse fixture is not active yet
        patch.setattr(sys, "argv", ["graphmatic_pl"])
        before = datetime.now(UTC)
        with contextlib.redirect_stdout(out):
            cli_main(["fit", *tiny(tmp)])
        after = datetime.now(UTC)
    return {"tmp": tmp, "run": tmp / "runs" / "quickstart" / "version_0", "stdout": out.getvalue(),
            "before": before, "after": after}


@pytest.fixture(scope="module")
def trained(trained_fit):
    return trained_fit["tmp"], trained_fit["run"]


def test_fit_writes_checkpoints_logs_and_tests_after_fit(trained):
    tmp, run = trained
    assert (run / "checkpoints" / "last.ckpt").is_file()
    assert list((run / "checkpoints").glob("best-epoch=*.ckpt"))
    assert list(run.glob("events.out.tfevents.*")) and (run / "config.yaml").is_file()
    # The test after the fit writes into the fit's eval/test-<split>/, not among the fit's own files.
    assert not (run / "metrics.json").exists() and not (run / "predictions.parquet").exists()
    metrics = json.loads((run / "eval" / "test-extrapolation" / "metrics.json").read_text())["extrapolation"]
    assert metrics["samples"] == 300
    for name in ("pos_err_cm", "orn_err_deg", "geo_err_deg"):
        assert {f"{name}_{s}" for s in ("mean", "std", "median", "p95", "max")} <= set(metrics)
    assert metrics["pos_err_cm_mean"] > 0 and -10 < metrics["r2"] <= 1


def test_fit_records_its_start_in_its_folder(trained_fit):
    run = trained_fit["run"]
    record = json.loads((run / "run.json").read_text())
    started = datetime.fromisoformat(record["started"])
    assert trained_fit["before"] <= started <= trained_fit["after"]
    # Written when the fit starts: before its first checkpoint and its first event.
    written = [p.stat().st_mtime for p in (*run.glob("checkpoints/*.ckpt"), *run.glob("events.out.tfevents.*"))]
    assert written and started.timestamp() <= min(written)
    assert record["command"].startswith("python -m graphmatic_pl fit --config quickstart ")
    assert record["from_checkpoint"] is None and record["resumed"] == []


def test_a_fit_that_tests_prints_the_packages_table_not_lightnings(trained_fit):
    out = trained_fit["stdout"]
    assert "extrapolation: 300 samples" in out and "baseline" in out  # PoseMetrics' table
    assert "Test metric" not in out  # Lightning's banner, which repeats the same keys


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
    expected = {"validation": 60, "early_stop": round(0.2 * 600), "extrapolation": 300}
    for split, samples in expected.items():
        name = f"each_split_{split}"
        cli_main(["test", *tiny(tmp, f"--ckpt_path={ckpt}", f"--split={split}",
                                f"--trainer.logger.init_args.name={name}")])
        out = capsys.readouterr().out
        assert f"{split}: {samples} samples" in out and "pos_err_cm" in out and "baseline" in out
        assert "Test metric" not in out
        assert not (tmp / "runs" / name).exists()  # the fit's eval/, whatever the logger's name
        results = json.loads((run / "eval" / f"test-{split}" / "metrics.json").read_text())
        assert list(results) == [split] and results[split]["samples"] == samples


def test_runs_are_named_after_the_first_config():
    from jsonargparse import Namespace

    from graphmatic_pl.cli.trainer import run_name

    def config(*files, name="graphmatic"):
        logger = Namespace(class_path="lightning.pytorch.loggers.TensorBoardLogger", init_args=Namespace(name=name))
        return Namespace(config=[Path(f) for f in files], trainer=Namespace(logger=logger))

    assert run_name(config("configs/rg-n-3-2-32.yaml", "configs/paper-schedule.yaml")) == "rg-n-3-2-32"
    assert run_name(config("configs/rg-n-5.yaml")) == "rg-n-5-4-35"  # a short name is its row
    assert run_name(config("configs/quickstart.yaml", name="mine")) == "mine"


@pytest.mark.parametrize("name", ["rg-n-5", "de-f-6-4-35", "quickstart"])
def test_print_config(name, capsys):
    with pytest.raises(SystemExit) as info:
        cli_main(["fit", "--config", name, "--print_config"])
    assert info.value.code in (0, None)
    assert "class_path: lightning.pytorch.callbacks.EarlyStopping" in capsys.readouterr().out


def test_every_subcommand_has_a_module_with_main():
    import importlib
    import importlib.util

    from graphmatic_pl.cli import SUBCOMMANDS

    for name, module in SUBCOMMANDS.items():
        if name == "reproduce" and importlib.util.find_spec(module) is None:
            continue  # being written
        assert callable(importlib.import_module(module).main), name


def test_nothing_outside_the_cli_imports_it():
    """The subcommands call the package, never the reverse: no import of graphmatic_pl.cli outside it."""
    import ast

    import graphmatic_pl

    package = Path(graphmatic_pl.__file__).parent
    for path in package.rglob("*.py"):
        if package / "cli" in path.parents or path == package / "__main__.py":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            assert not any(n == "graphmatic_pl.cli" or n.startswith("graphmatic_pl.cli.") for n in names), path


def test_the_data_tells_the_model_whether_its_graphs_carry_feedback(trained, capsys):
    """``model.feedback`` is linked from ``data.feedback``: feedback rounds fit from the command line, on the
    feedback graphs' wider nodes, with no model setting but the rounds."""
    tmp, _ = trained
    args = ["fit", *tiny(tmp, "--data.feedback=true", "--model.target=residual", "--model.rounds=2",
                         "--trainer.fast_dev_run=true", "--test_after_fit=false")]
    code, line, _ = run_main(args, capsys)
    assert code in (0, None), line


def test_bad_inputs(trained, capsys, tmp_path):
    tmp, run = trained
    ckpt = run / "checkpoints" / "last.ckpt"
    cases = [
        ([], "no subcommand: expected one of generate, fit"),
        (["rg-n-5"], "unknown subcommand 'rg-n-5': expected one of generate, fit"),
        (["fit", "--config", "rg-n-7"], "unknown config 'rg-n-7'"),
        (["fit", "--config", "no/such.yaml"], "config file 'no/such.yaml' does not exist"),
        (["test", *tiny(tmp, f"--ckpt_path={ckpt}", "--split=holdout")], 'Parser key "data.test_split"'),
        (["fit", *tiny(tmp, "--data.batch_size=many")], 'Parser key "data.batch_size"'),
        (["fit", *tiny(tmp, "--model.hidden_units=2.5")], 'Parser key "model.hidden_units"'),
        (["test", *tiny(tmp, f"--ckpt_path={ckpt}", "--data.mode=de")], "trained with data.mode=rg"),
        (["test", *tiny(tmp, f"--ckpt_path={ckpt}", "--data.family=dof5")], "trained with data.family=dof3"),
        (["test", *tiny(tmp, f"--ckpt_path={ckpt}", "--data.length_sampling=clipped")],
         "trained with data.length_sampling=rule"),
        (["test", *tiny(tmp, f"--ckpt_path={ckpt}", "--data.edge_features=receiver")],
         "trained with data.edge_features=pair"),
        (["test", *tiny(tmp, f"--ckpt_path={ckpt}", "--data.orientation=matrix")], "trained with data.orientation=rpy"),
        (["test", *tiny(tmp, "--ckpt_path=missing.ckpt")], "--ckpt_path 'missing.ckpt' does not exist"),
        (["fit", *tiny(tmp, "--ckpt_path=missing.ckpt")], "--ckpt_path 'missing.ckpt' does not exist"),
        (["fit", *tiny(tmp, f"--ckpt_path={ckpt}", "--data.mode=de")], "trained with data.mode=rg"),
        (["test", *tiny(tmp, "--ckpt_path=best")], "--ckpt_path best: names a checkpoint of the current fit"),
        (["fit", *tiny(tmp, "--trainer.max_epochs=-1", "--model.schedule_epochs=null")],
         "the one-cycle schedule needs a finite number"),
        (["test", *tiny(tmp, f"--ckpt_path={ckpt}", "--data.validation_samples=0", "--split=validation")],
         "split 'validation': this dataset has none"),
        (["fit", *tiny(tmp, "--model.rounds=2")], "model.rounds 2: each round after the first replaces the feedback"),
        (["fit", *tiny(tmp, "--model.angle_loss=0")], "model.angle_loss 0.0, model.pose_loss 0.0: expected weights"),
        (["fit", *tiny(tmp, "--model.message_rounds=0")], "model.message_rounds 0: expected >= 1"),
        (["fit", *tiny(tmp, "--model.message_l1=-0.1")], "model.message_l1 -0.1: expected a weight >= 0"),
    ]
    bad_ckpt = tmp_path / "broken.ckpt"
    bad_ckpt.write_bytes(b"not a checkpoint")
    cases.append((["test", *tiny(tmp, f"--ckpt_path={bad_ckpt}")], "is not a readable checkpoint"))
    not_lightning = tmp_path / "tensor.ckpt"
    __import__("torch").save({"weights": 1}, not_lightning)
    cases.append((["test", *tiny(tmp, f"--ckpt_path={not_lightning}")], "is not a Lightning checkpoint"))
    for args, fragment in cases:
        code, line, _ = run_main(args, capsys)
        assert code == 2, (args[-3:], line)
        assert line.startswith("error: ") and fragment in line, (fragment, line)


@pytest.mark.slow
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
    one = json.loads((run / "eval" / "test-validation" / "metrics.json").read_text())["validation"]
    # 61 samples in batches of 16 (16, 16, 16, 13) over 2 ranks: uneven shares, and the distributed sampler
    # repeats a batch to even out the count; the metrics must still be those of the 61 samples.
    multi = subprocess.run([*base, "test", *tiny(tmp, f"--ckpt_path={ckpt}", "--split=validation", *uneven,
                                                 "--trainer.logger.init_args.name=multi", *ddp)],
                           capture_output=True, text=True, timeout=600)
    assert multi.returncode == 0, multi.stderr[-3000:]
    two = json.loads((run / "eval" / "test-validation" / "metrics.json").read_text())["validation"]
    assert one["samples"] == two["samples"] == 61
    assert one.keys() == two.keys()
    for key in one:
        assert two[key] == pytest.approx(one[key], rel=1e-5, abs=1e-6), key


# --- what fit learns ----------------------------------------------------------------------------------

@pytest.mark.slow
def test_fit_learns_and_beats_its_baseline(tmp_path):
    """A small DE-F-3 run: the losses fall and the model beats the best constant on unseen link lengths, under
    both angle measures (a higher rate than the paper's, so that 30 short epochs suffice; at 15 the position
    error still equalled the baseline's: 36.9 against 36.4 cm)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    args = tiny(tmp_path, "--data.mode=de", "--data.connectivity=full", "--data.samples_per_config=3000",
                "--data.validation_samples=300", "--data.batch_size=128", "--trainer.max_epochs=30",
                "--model.max_lr=0.01", "--trainer.logger.init_args.name=learns", "--split=validation")
    cli_main(["fit", *args])
    run = tmp_path / "runs" / "learns" / "version_0"
    scalars = {}
    for events in run.glob("events.out.tfevents.*"):
        acc = EventAccumulator(str(events))
        acc.Reload()
        for tag in ("train/loss_epoch", "early_stop/loss"):
            if tag in acc.Tags()["scalars"]:
                scalars[tag] = [e.value for e in acc.Scalars(tag)]
    for tag, values in scalars.items():
        assert len(values) == 30 and values[-1] < 0.5 * values[0], (tag, values)
    metrics = json.loads((run / "eval" / "test-validation" / "metrics.json").read_text())["validation"]
    # The best constant explains next to nothing under its own measure; the model most of the variance.
    assert abs(metrics["baseline_r2"]) < 0.1 and abs(metrics["baseline_r2_wrapped"]) < 0.2
    assert metrics["r2"] > 0.5 and metrics["r2_wrapped"] > 0.5
    assert metrics["pos_err_cm_mean"] < 0.9 * metrics["baseline_pos_err_cm_mean"]
    assert metrics["geo_err_deg_mean"] < 0.6 * metrics["baseline_geo_err_deg_mean"]


# --- test, validate, predict find what fit made -------------------------------------------------------

# An evaluation restores no callback state: Lightning would warn that the checkpoint's folder changed.
@pytest.mark.filterwarnings("error:The dirpath has changed")
@pytest.mark.filterwarnings("error:Be aware that when using `ckpt_path`")
def test_bare_test_uses_the_best_checkpoint_of_the_last_fit(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    settings = [a for a in tiny(tmp_path, "--trainer.max_epochs=3", "--test_after_fit=false")
                if not a.startswith("--trainer.logger.init_args.save_dir")]
    cli_main(["fit", *settings])  # into ./runs/quickstart/version_0
    capsys.readouterr()
    best = sorted((tmp_path / "runs" / "quickstart" / "version_0" / "checkpoints").glob("best-*.ckpt"))
    assert len(best) == 1
    cli_main(["test", "--split", "extrapolation"])
    out = capsys.readouterr().out
    assert f"using checkpoint runs/quickstart/version_0/checkpoints/{best[0].name}" in out
    tested = tmp_path / "runs" / "quickstart" / "version_0" / "eval" / "test-extrapolation" / "metrics.json"
    bare = json.loads(tested.read_text())
    cli_main(["test", *settings, f"--ckpt_path={best[0]}", "--split=extrapolation"])
    assert json.loads(tested.read_text()) == bare
    cli_main(["test", *settings, "--split=extrapolation"])  # the config given, no checkpoint: the same one
    assert f"using checkpoint runs/quickstart/version_0/checkpoints/{best[0].name}" in capsys.readouterr().out
    assert json.loads(tested.read_text()) == bare
    assert not (tmp_path / "runs" / "quickstart" / "version_1").exists()  # no folder beside the fit


def test_no_checkpoint_to_find_is_one_line_and_generates_nothing(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    for args in (["test", "--split", "extrapolation"], ["validate"], ["predict"],
                 ["test", *tiny(tmp_path)], ["fit", *tiny(tmp_path, "--ckpt_path=last")]):
        code, line, _ = run_main(args, capsys)
        assert code == 2 and line.startswith("error: ") and "looked for" in line, (args[0], line)
    assert not (tmp_path / "data").exists()


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _fit_files_kept(before: dict[str, bytes], after: dict[str, bytes]) -> bool:
    """Whether ``after`` keeps every file of ``before`` outside ``eval/`` as it was, and differs under ``eval/``
    only (an earlier evaluation of the same command and split is replaced)."""
    def fits(files):
        return {k: v for k, v in files.items() if not k.startswith("eval/")}

    return fits(after) == fits(before)


def _saved_version(config: Path, version) -> None:
    """Give a run's config.yaml a logger version, as a resumed fit saves it."""
    import yaml

    saved = yaml.safe_load(config.read_text())
    saved["trainer"]["logger"]["init_args"]["version"] = version
    config.write_text(yaml.safe_dump(saved))


@pytest.fixture
def fit_copy(trained, tmp_path) -> tuple[Path, Path]:
    """A copy of the module's fit in a runs folder of its own: (runs folder, the fit's folder)."""
    root = tmp_path / "runs"
    shutil.copytree(trained[1], root / "quickstart" / "version_0")
    return root, root / "quickstart" / "version_0"


@pytest.mark.parametrize("subcommand, version", [("test", "0"), ("predict", "version_0"), ("validate", "0")])
def test_an_evaluation_never_writes_into_a_fits_folder(trained, fit_copy, subcommand, version):
    tmp, _ = trained
    root, fit = fit_copy
    before = _files(fit)
    cli_main([subcommand, *tiny(tmp, f"--ckpt_path={fit / 'checkpoints' / 'last.ckpt'}", "--split=validation",
                                f"--trainer.logger.init_args.save_dir={root}",
                                f"--trainer.logger.init_args.version={version}")])
    assert _fit_files_kept(before, _files(fit))
    split = "early_stop" if subcommand == "validate" else "validation"
    assert (fit / "eval" / f"{subcommand}-{split}" / "config.yaml").is_file()  # the fit's eval/, whatever the version
    assert not (root / "quickstart" / "version_1").exists()


def test_a_bare_test_writes_beside_a_fit_whose_config_names_its_version(fit_copy):
    root, fit = fit_copy
    _saved_version(fit / "config.yaml", 0)  # an integer; the resumed fit of the kill test saves "version_0"
    before = _files(fit)
    cli_main(["test", "--split", "validation", f"--trainer.logger.init_args.save_dir={root}"])
    assert _fit_files_kept(before, _files(fit))
    assert (fit / "eval" / "test-validation" / "metrics.json").is_file()


@pytest.mark.parametrize("where", ["save_dir inside the fit", "no logger, root dir the fit"])
def test_an_evaluation_that_would_write_inside_a_fits_folder_is_refused(trained, fit_copy, where, tmp_path,
                                                                        monkeypatch, capsys):
    tmp, _ = trained
    root, fit = fit_copy
    monkeypatch.chdir(tmp_path)
    # A checkpoint that is no fit's (a fit's own goes to its eval/ whatever the logger says): the logger decides.
    foreign = tmp_path / "foreign.ckpt"
    shutil.copy(fit / "checkpoints" / "last.ckpt", foreign)
    before = _files(fit)
    into = ([f"--trainer.logger.init_args.save_dir={fit}"] if where.startswith("save_dir")
            else ["--trainer.logger=false", f"--trainer.default_root_dir={fit}"])
    code, line, _ = run_main(["test", *tiny(tmp, f"--ckpt_path={foreign}", "--split=validation", *into)], capsys)
    assert code == 2 and line.startswith(f"error: test: it would write into {fit}, the folder of a fit"), line
    assert _files(fit) == before


def test_the_bare_lookup_takes_the_fit_that_started_last_not_the_newest_checkpoint(trained, tmp_path, capsys):
    tmp, run = trained
    root = tmp_path / "runs"
    older = root / "quickstart" / "version_0"
    shutil.copytree(run, older)  # with its run.json: started when the module's fit did
    cli_main(["fit", *tiny(tmp, f"--trainer.logger.init_args.save_dir={root}", "--trainer.max_epochs=1",
                           "--test_after_fit=false")])
    newer = root / "quickstart" / "version_1"
    later = time.time() + 3600
    for ckpt in (older / "checkpoints").glob("*.ckpt"):
        os.utime(ckpt, (later, later))  # as if the older fit's loss had improved last
    capsys.readouterr()
    cli_main(["test", "--split", "validation", f"--trainer.logger.init_args.save_dir={root}"])
    out = capsys.readouterr().out
    started = datetime.fromisoformat(json.loads((newer / "run.json").read_text())["started"])
    best = best_checkpoint(newer)
    assert best.name.startswith("best-epoch=")
    assert f"test: using checkpoint {best} (the best epoch of {newer}; most recent fit: started " \
           f"{started:%Y-%m-%d %H:%M:%S} UTC; settings from its config.yaml)" in out, out
    # A run with only its last.ckpt says so instead of calling it the best.
    best.unlink()
    from graphmatic_pl.cli.trainer import _latest_run_arguments

    _latest_run_arguments(["test", f"--trainer.logger.init_args.save_dir={root}"])
    out = capsys.readouterr().out
    assert f"using checkpoint {newer / 'checkpoints' / 'last.ckpt'} (last.ckpt of {newer}, which has no " \
           "best-*.ckpt; most recent fit" in out, out


def test_predict_writes_the_splits_predictions(trained, capsys):
    tmp, run = trained
    cli_main(["predict", *tiny(tmp, f"--ckpt_path={run / 'checkpoints' / 'last.ckpt'}", "--split=validation",
                               "--trainer.logger.init_args.name=predict")])
    frame = pd.read_parquet(run / "eval" / "predict-validation" / "predictions.parquet")
    assert len(frame) == 60 and sorted(frame["sample"]) == list(range(60))


def test_predictions_recompute_every_figure_of_metrics_json(trained):
    """metrics.json follows from predictions.parquet alone, recomputed here with numpy."""
    _, run = trained
    frame = pd.read_parquet(run / "eval" / "test-extrapolation" / "predictions.parquet")
    metrics = json.loads((run / "eval" / "test-extrapolation" / "metrics.json").read_text())["extrapolation"]
    n = 3
    columns = ["sample", "config_id", "reach_m"]
    for i in range(1, n + 1):
        columns += [f"theta_{k}_{i}" for k in ("true", "pred", "ref", "baseline", "baseline_wrapped")] + \
            [f"{k}_{i}" for k in ("a", "d", "alpha", "theta_off")]
    pose = ["x", "y", "z", "roll", "pitch", "yaw"]
    errors = ("pos_err_cm", "pos_err_reach_pct", "orn_err_deg", "geo_err_deg")
    columns += pose + [f"{p}_pred" for p in pose] + list(errors) + [f"baseline_{e}" for e in errors]
    assert list(frame.columns) == columns
    assert len(frame) == metrics["samples"] and frame["sample"].is_unique

    def r2(pred, true):
        return 1 - ((pred - true) ** 2).sum() / ((true - true.mean()) ** 2).sum()

    def wrap(angle):
        return (angle + np.pi) % (2 * np.pi) - np.pi

    def r2_wrapped(pred, true):
        # SS_tot about the least-squares constant on the circle: a 0.05 deg grid, then Brent's method around
        # its best point (scipy), independent of the exact branch search the package uses.
        from scipy.optimize import minimize_scalar

        def cost(c):
            return (wrap(true - c) ** 2).sum()

        grid = np.radians(np.arange(0, 360, 0.05))
        start = grid[np.argmin([cost(c) for c in grid])]
        step = np.radians(0.05)
        found = minimize_scalar(cost, bounds=(start - step, start + step), method="bounded",
                                options={"xatol": 1e-12})
        return 1 - (wrap(pred - true) ** 2).sum() / min(found.fun, cost(start))

    true = frame[[f"theta_true_{i}" for i in (1, 2, 3)]].to_numpy().ravel()
    for prefix, key in (("", "theta_pred"), ("baseline_", "theta_baseline")):
        pred = frame[[f"{key}_{i}" for i in (1, 2, 3)]].to_numpy().ravel()
        assert metrics[f"{prefix}r2"] == pytest.approx(r2(pred, true), rel=1e-9, abs=1e-12)
        assert metrics[f"{prefix}loss"] == pytest.approx(((pred - true) ** 2).mean(), rel=1e-9, abs=1e-12)
    for prefix, key in (("", "theta_pred"), ("baseline_", "theta_baseline_wrapped")):
        pred = frame[[f"{key}_{i}" for i in (1, 2, 3)]].to_numpy().ravel()
        assert metrics[f"{prefix}loss_wrapped"] == pytest.approx((wrap(pred - true) ** 2).mean(), rel=1e-9)
        assert metrics[f"{prefix}r2_wrapped"] == pytest.approx(r2_wrapped(pred, true), rel=1e-6, abs=1e-9)
    # Reach: the sum of the row's link lengths (dof3: d_1, a_2, a_3), and the position error as its share.
    np.testing.assert_allclose(frame["reach_m"], frame["d_1"] + frame["a_2"] + frame["a_3"], rtol=1e-12)
    for prefix in ("", "baseline_"):
        np.testing.assert_allclose(frame[f"{prefix}pos_err_reach_pct"], frame[f"{prefix}pos_err_cm"] / frame["reach_m"],
                                   rtol=1e-12)
    # The errors of the model's row from the poses in the row, by hand.
    xyz, xyz_pred = frame[["x", "y", "z"]].to_numpy(), frame[["x_pred", "y_pred", "z_pred"]].to_numpy()
    np.testing.assert_allclose(frame["pos_err_cm"], 100 * np.linalg.norm(xyz - xyz_pred, axis=1), rtol=1e-6)
    diff = np.abs(frame[pose[3:]].to_numpy() - frame[[f"{p}_pred" for p in pose[3:]]].to_numpy()) % (2 * np.pi)
    np.testing.assert_allclose(frame["orn_err_deg"], np.degrees(np.minimum(diff, 2 * np.pi - diff).mean(1)),
                               rtol=1e-6, atol=1e-6)
    geo = rotation_angle_deg(rpy_matrix(frame[pose[3:]].to_numpy()), rpy_matrix(frame[[f"{p}_pred" for p in pose[3:]]]
                                                                                 .to_numpy()))
    np.testing.assert_allclose(frame["geo_err_deg"], geo, atol=2e-3)
    # The predicted pose is the closed-form pose of theta_pred with the row's own D-H values.
    theta = frame[[f"theta_pred_{i}" for i in (1, 2, 3)]].to_numpy()
    position, _ = dof3_pose(theta, frame["d_1"].to_numpy(), frame["a_2"].to_numpy(), frame["a_3"].to_numpy())
    np.testing.assert_allclose(xyz_pred, position, atol=1e-9)
    # Every statistic of metrics.json, from the columns.
    for prefix in ("", "baseline_"):
        for name in errors:
            values = frame[f"{prefix}{name}"].to_numpy()
            expected = {"mean": values.mean(), "std": values.std(ddof=1), "median": np.median(values),
                        "p95": np.percentile(values, 95), "max": values.max()}
            for stat, value in expected.items():
                assert metrics[f"{prefix}{name}_{stat}"] == pytest.approx(value, rel=1e-9, abs=1e-12), (name, stat)
    # RG: the share of samples the model made worse than theta_ref, per error.
    for name in ("pos_err_cm", "orn_err_deg", "geo_err_deg"):
        worse = 100 * (frame[name] > frame[f"baseline_{name}"]).mean()
        assert metrics[f"{name}_worse_than_ref_pct"] == pytest.approx(worse, rel=1e-12, abs=1e-12), name
    figures = {k for k in metrics if k != "samples"}
    assert len(figures) == 2 * (4 + 4 * 5) + 3  # nothing in metrics.json that the test above did not recompute


# --- training survives being killed -------------------------------------------------------------------

@pytest.mark.slow
def test_fit_killed_and_resumed_ends_as_an_uninterrupted_fit(tmp_path, monkeypatch, capsys):
    base = [sys.executable, "-m", "graphmatic_pl", "fit"]
    args = tiny(tmp_path, "--data.samples_per_config=800", "--data.batch_size=32", "--trainer.max_epochs=4")
    whole = subprocess.run([*base, *args, "--trainer.logger.init_args.name=whole"], capture_output=True, text=True,
                           timeout=600)
    assert whole.returncode == 0, whole.stderr[-3000:]
    killed = subprocess.Popen([*base, *args, "--trainer.logger.init_args.name=killed"], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    last = tmp_path / "runs" / "killed" / "version_0" / "checkpoints" / "last.ckpt"
    deadline = time.monotonic() + 300
    while not last.is_file() and killed.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    killed.send_signal(signal.SIGKILL)
    assert killed.wait(timeout=60) == -signal.SIGKILL, "the run ended before it could be killed"
    epoch = torch.load(last, weights_only=False)["epoch"]
    assert epoch < 3  # killed during training, not after it
    resumed = subprocess.run([*base, *args, "--trainer.logger.init_args.name=killed", "--ckpt_path=last"],
                             capture_output=True, text=True, timeout=600)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert "resuming" in resumed.stdout
    assert not (tmp_path / "runs" / "killed" / "version_1").exists()  # resumed in its own folder
    one = json.loads((tmp_path / "runs" / "whole" / "version_0" / "eval" / "test-extrapolation" / "metrics.json")
                     .read_text())
    two = json.loads((tmp_path / "runs" / "killed" / "version_0" / "eval" / "test-extrapolation" / "metrics.json")
                     .read_text())
    assert one == two
    states = [torch.load(tmp_path / "runs" / name / "version_0" / "checkpoints" / "last.ckpt", weights_only=False)
              for name in ("whole", "killed")]
    assert states[0]["epoch"] == states[1]["epoch"] == 3
    for key, value in states[0]["state_dict"].items():
        assert torch.equal(value, states[1]["state_dict"][key]), key
    # The resume is recorded in the fit's run.json, after its start; the fit keeps its start.
    record = json.loads((tmp_path / "runs" / "killed" / "version_0" / "run.json").read_text())
    assert [r["from_checkpoint"] for r in record["resumed"]] == [str(last)]
    assert record["resumed"][0]["command"].endswith("--ckpt_path=last")
    resumed_at = datetime.fromisoformat(record["resumed"][0]["at"])
    assert datetime.fromisoformat(record["started"]) < resumed_at
    # The resumed run saved its folder's version in its config.yaml; a bare test still writes into its eval/. The
    # most recent fit is the one resumed last.
    monkeypatch.chdir(tmp_path)
    saved = (tmp_path / "runs" / "killed" / "version_0" / "config.yaml").read_text()
    assert "version: version_0" in saved
    capsys.readouterr()
    cli_main(["test", "--split", "validation", f"--trainer.logger.init_args.save_dir={tmp_path / 'runs'}"])
    assert f"most recent fit: resumed {resumed_at:%Y-%m-%d %H:%M:%S} UTC" in capsys.readouterr().out
    assert (tmp_path / "runs" / "killed" / "version_0" / "eval" / "test-validation" / "metrics.json").is_file()
    assert not (tmp_path / "runs" / "killed" / "version_1").exists()
    assert (tmp_path / "runs" / "killed" / "version_0" / "config.yaml").read_text() == saved
