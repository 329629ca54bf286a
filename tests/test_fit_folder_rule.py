"""What a fit wrote is the fit's: no later command overwrites or removes it, and each writes where the one rule of
:mod:`graphmatic_pl.run_folder` says (``eval/<command>-<split>/``, ``distilled/``, ``analysis/``).

Every test works on a copy of the shared tiny fits of ``tests/conftest.py`` and fingerprints the copy's files (path,
sha256, modification time) around the command: the after-fit test, ``test`` (also bare, also ``--distilled``),
``validate``, ``predict``, ``analyze``, ``distill`` and ``solve``.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import sys
from pathlib import Path

import pytest

from graphmatic_pl.run_folder import DERIVED, best_checkpoint, evaluation_folder, fit_owning
from tests.conftest import run_main


@pytest.fixture(autouse=True)
def plain_argv(monkeypatch):
    monkeypatch.setattr(sys, "argv", ["graphmatic_pl"])


def fingerprint(fit: Path) -> dict[str, tuple[str, int]]:
    """Every file of a fit's folder outside its derived subfolders: relative path -> (sha256, mtime in ns)."""
    return {str(p.relative_to(fit)): (hashlib.sha256(p.read_bytes()).hexdigest(), p.stat().st_mtime_ns)
            for p in sorted(fit.rglob("*")) if p.is_file() and p.relative_to(fit).parts[0] not in DERIVED}


def derived(fit: Path) -> set[str]:
    """The files under the fit's derived subfolders."""
    return {str(p.relative_to(fit)) for name in DERIVED for p in (fit / name).rglob("*") if p.is_file()}


def assert_kept(fit: Path, before: dict[str, tuple[str, int]]) -> None:
    after = fingerprint(fit)
    assert not before.keys() - after.keys(), f"removed: {sorted(before.keys() - after.keys())}"
    changed = sorted(k for k in before if after[k] != before[k])
    assert not changed, f"changed: {changed}"
    assert not after.keys() - before.keys(), f"written among the fit's files: {sorted(after.keys() - before.keys())}"


@pytest.fixture(params=["rg", "de"])
def fit(request, tmp_path) -> Path:
    """A copy of a shared tiny fit (``<tmp>/runs/quickstart/version_0``), without anything derived from it."""
    source = request.getfixturevalue(f"{request.param}_fit")
    folder = tmp_path / "runs" / "quickstart" / "version_0"
    shutil.copytree(source, folder, ignore=lambda where, names: [n for n in names if n in DERIVED]
                    if Path(where) == source else [])
    return folder


@pytest.fixture
def rg(rg_fit, tmp_path) -> Path:
    folder = tmp_path / "runs" / "quickstart" / "version_0"
    shutil.copytree(rg_fit, folder, ignore=lambda where, names: [n for n in names if n in DERIVED]
                    if Path(where) == rg_fit else [])
    return folder


def quiet(*args: str) -> list[str]:
    return [*args, "--trainer.enable_progress_bar=false", "--trainer.enable_model_summary=false"]


@pytest.mark.parametrize("subcommand, split", [("test", "extrapolation"), ("validate", "early_stop"),
                                               ("predict", "validation")])
def test_an_evaluation_writes_into_the_fits_eval_only(fit, subcommand, split, capsys):
    before = fingerprint(fit)
    # The logger pointed at the fit's own folder and version: the rule puts the evaluation in eval/ regardless.
    args = quiet(subcommand, "--config", str(fit / "config.yaml"), f"--ckpt_path={best_checkpoint(fit)}",
                 f"--split={split}", f"--trainer.logger.init_args.save_dir={fit.parents[1]}",
                 "--trainer.logger.init_args.version=version_0")
    code, line, out = run_main(args, capsys)
    assert code in (0, None), line
    assert_kept(fit, before)
    folder = evaluation_folder(fit, subcommand, split)
    assert f"{subcommand}: writing to {folder}" in out
    assert (folder / "config.yaml").is_file() and derived(fit) <= {f"eval/{subcommand}-{split}/{p.name}"
                                                                   for p in folder.iterdir()}
    if subcommand != "validate":
        assert json.loads((folder / "metrics.json").read_text())[split]["samples"] > 0
        assert (folder / "predictions.parquet").is_file()


def test_a_bare_test_and_a_rerun(rg, capsys):
    before = fingerprint(rg)
    for _ in range(2):  # the second replaces the first's eval/test-validation/
        code, line, out = run_main(quiet("test", "--split", "validation",
                                         f"--trainer.logger.init_args.save_dir={rg.parents[1]}"), capsys)
        assert code in (0, None), line
        assert_kept(rg, before)
    assert (evaluation_folder(rg, "test", "validation") / "metrics.json").is_file()
    assert sorted(p.name for p in rg.parent.iterdir()) == ["version_0"]  # nothing beside the fit


def test_the_test_after_fit_writes_into_the_fits_eval(rg, monkeypatch, capsys):
    """A fit with --test_after_fit=true: its test writes nothing among the fit's files (fingerprinted between the
    fit's end and the test's). The fit here is a resume of the copy's last.ckpt at its last epoch: no training,
    the after-fit test only."""
    from graphmatic_pl.cli.trainer import GraphMaticCLI

    original, seen = GraphMaticCLI.after_fit, {}

    def fingerprinted(cli):
        seen["before"] = fingerprint(rg)
        original(cli)
        seen["after"] = fingerprint(rg)

    monkeypatch.setattr(GraphMaticCLI, "after_fit", fingerprinted)
    code, line, out = run_main(quiet("fit", "--config", str(rg / "config.yaml"),
                                     f"--ckpt_path={rg / 'checkpoints' / 'last.ckpt'}", "--test_after_fit=true",
                                     f"--trainer.logger.init_args.save_dir={rg.parents[1]}"), capsys)
    assert code in (0, None), line
    assert f"fit: resuming {rg / 'checkpoints' / 'last.ckpt'} in {rg}" in out
    assert seen["after"] == seen["before"], sorted(k for k in seen["after"].keys() | seen["before"].keys()
                                                   if seen["after"].get(k) != seen["before"].get(k))
    folder = evaluation_folder(rg, "test", "extrapolation")
    assert f"metrics written to {folder / 'metrics.json'}" in out
    assert (folder / "predictions.parquet").is_file() and list(folder.glob("events.out.tfevents.*"))
    assert (folder / "hparams.yaml").is_file()  # the test's hyperparameters: not the fit's hparams.yaml
    assert not (rg / "metrics.json").exists()


def test_analyze_writes_into_the_analysis_of_what_it_read(rg, capsys):
    run_main(quiet("test", "--config", str(rg / "config.yaml"), f"--ckpt_path={best_checkpoint(rg)}",
                   "--split=extrapolation"), capsys)
    before = fingerprint(rg)
    code, line, out = run_main(["analyze", str(rg)], capsys)  # the fit's folder: its one evaluation with predictions
    assert code in (0, None), line
    assert_kept(rg, before)
    analysis = evaluation_folder(rg, "test", "extrapolation") / "analysis"
    assert (analysis / "analysis.json").is_file() and (analysis / "worst_position_hist.png").is_file()
    assert f"figures written to {analysis}" in out
    # A fit of an earlier release kept its after-fit test's predictions beside its own files: read, not touched.
    shutil.copy(evaluation_folder(rg, "test", "extrapolation") / "predictions.parquet", rg / "predictions.parquet")
    before = fingerprint(rg)
    code, line, _ = run_main(["analyze", str(rg)], capsys)
    assert code in (0, None), line
    assert_kept(rg, before)
    assert (rg / "analysis" / "analysis.json").is_file()
    # Two evaluations with predictions: one line naming them, nothing written.
    (rg / "predictions.parquet").unlink()
    run_main(quiet("predict", "--config", str(rg / "config.yaml"), f"--ckpt_path={best_checkpoint(rg)}",
                   "--split=validation"), capsys)
    code, line, _ = run_main(["analyze", str(rg)], capsys)
    assert code == 2 and "is a fit's folder with 2 evaluations; pass one of" in line, line


def test_distill_and_test_distilled_write_into_distilled_and_eval(rg, monkeypatch, capsys):
    """``distill`` through the command line with the search replaced by a stand-in (the real one is
    tests/symbolic's), then ``test --distilled`` of what it wrote."""
    pytest.importorskip("sympy")
    from graphmatic_pl.symbolic import distill as module

    def stand_in(X, y, names, keep, held, offset=None, **options):
        text = "0" if offset is None else f"{names[offset]} + (0)"
        return {"expression": text, "complexity": 1, "r2_fit": 1.0, "front": [],
                **{f"r2_{split}": 1.0 for split in held}}

    monkeypatch.setattr(module, "_fit", stand_in)
    monkeypatch.setattr(module, "require", lambda library: None)
    before = fingerprint(rg)
    code, line, out = run_main(["distill", str(rg), "--samples", "20", "--components", "1"], capsys)
    assert code in (0, None), line
    assert_kept(rg, before)
    distilled = rg / "distilled" / "distilled.json"
    assert distilled.is_file() and (rg / "distilled" / "distilled.md").is_file()
    assert not (rg / "distilled" / module.PROGRESS).exists()
    code, line, out = run_main(quiet("test", "--distilled", str(distilled), "--split", "extrapolation"), capsys)
    assert code in (0, None), line
    assert_kept(rg, before)
    metrics = evaluation_folder(rg, "test", "extrapolation", distilled=True) / "metrics.json"
    assert json.loads(metrics.read_text())["extrapolation"]["samples"] > 0


def test_solve_never_writes_among_a_fits_files(rg, rg_fit, tmp_path, capsys):
    from tests.ik.test_table import targets

    targets(rg_fit, with_reference=True, rows=20).to_parquet(tmp_path / "t.parquet")
    before = fingerprint(rg)
    for output in (rg / "config.yaml", rg / "checkpoints" / "last.ckpt", rg / "solved.parquet"):
        code, line, _ = run_main(["solve", "--ckpt_path", str(rg), "--input", str(tmp_path / "t.parquet"),
                                  "--output", str(output), "--quiet"], capsys)
        assert code == 2 and line == (f"error: --output '{output}' is in the folder of the fit '{rg}', which holds "
                                      "only what the fit wrote; name a file outside it (or under its eval/)"), line
        assert_kept(rg, before)
    assert not (rg / "solved.parquet").exists()
    for output in (tmp_path / "solved.parquet", rg / "eval" / "solved.parquet"):
        output.parent.mkdir(exist_ok=True)
        code, line, _ = run_main(["solve", "--ckpt_path", str(rg), "--input", str(tmp_path / "t.parquet"),
                                  "--output", str(output), "--quiet"], capsys)
        assert code in (0, None) and output.is_file(), line
        assert_kept(rg, before)


def test_what_belongs_to_a_fit(rg, tmp_path):
    from graphmatic_pl.analyze import ANALYSIS

    assert ANALYSIS in DERIVED
    assert fit_owning(rg) == fit_owning(rg / "config.yaml") == fit_owning(rg / "checkpoints" / "x.ckpt") == rg
    assert fit_owning(rg / "new" / "file") == rg
    for name in DERIVED:
        assert fit_owning(rg / name / "anything") is None
    assert fit_owning(rg.parent) is None and fit_owning(tmp_path / "elsewhere.parquet") is None
