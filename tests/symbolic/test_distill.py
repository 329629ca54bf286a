"""``distill`` and ``test --distilled`` from the command line: a small run distilled in seconds, the distilled model
tested as any model, and the bad inputs as one line each."""

import importlib.util
import json
import shutil
import sys

import pytest

from graphmatic_pl.data.features import edge_template
from graphmatic_pl.run_folder import best_checkpoint
from graphmatic_pl.symbolic.record import edge_feature_names, node_feature_names
from tests.conftest import run_main

pytest.importorskip("sympy")


@pytest.fixture(autouse=True)
def plain_argv(monkeypatch):
    monkeypatch.setattr(sys, "argv", ["graphmatic_pl"])


@pytest.fixture
def run(rg_fit, tmp_path):
    """A copy of the tiny RG fit, so that what a test writes into it stays its own."""
    folder = tmp_path / "quickstart" / "version_0"
    shutil.copytree(rg_fit, folder)
    return folder


def reference_only(run):
    """A distillation by hand whose phi_v returns theta_ref and whose messages are 0: the baseline's model."""
    template = edge_template(3, "neighbour")
    names = {"mode": "rg", "orientation": "rpy", "feedback": False}
    distilled = {
        "format": 1, "checkpoint": str(best_checkpoint(run).relative_to(run)), "template": template.tolist(),
        "edge_names": [node_feature_names(s, **names) + node_feature_names(r, **names)
                       + edge_feature_names(s, r, "pair") for s, r in template.t().tolist()],
        "node_names": [node_feature_names(j, **names) + [f"m{c + 1}" for c in range(6)] for j in range(3)],
        "edges": [{"components": [{"expression": "0"} for _ in range(6)]} for _ in range(4)],
        "nodes": [{"outputs": [{"expression": f"theta_ref{j + 1}"}]} for j in range(3)],
    }
    path = run / "distilled.json"
    path.write_text(json.dumps(distilled))
    return path


def test_the_distilled_model_is_tested_as_any_model(run, tmp_path, capsys):
    path = reference_only(run)
    out = tmp_path / "tests"
    code, line, printed = run_main(["test", "--distilled", str(path), "--split", "extrapolation",
                                    f"--trainer.logger.init_args.save_dir={out}",
                                    "--trainer.enable_progress_bar=false"], capsys)
    assert code in (0, None), line
    assert "the distilled layer of" in printed
    folder = run / "eval" / "test-extrapolation-distilled"  # the fit's eval/, whatever the logger's save_dir
    metrics = json.loads((folder / "metrics.json").read_text())["extrapolation"]
    assert (folder / "predictions.parquet").is_file()
    # theta = theta_ref exactly: the baseline's figures, to the last digit
    assert metrics["pos_err_cm_mean"] == pytest.approx(metrics["baseline_pos_err_cm_mean"], rel=1e-6)
    assert metrics["loss"] == pytest.approx(metrics["baseline_loss"], rel=1e-6)


# A real Operon search end to end (about 13 s): the whole suite only; the fast set runs distill with a stand-in search
# (tests/test_fit_folder_rule.py) and the searches themselves (tests/symbolic/test_regress.py).
@pytest.mark.slow
@pytest.mark.skipif(importlib.util.find_spec("pyoperon") is None, reason="the symbolic extra is not installed")
def test_distill_writes_its_formulas_and_they_replace_the_mlps(run, tmp_path, capsys):
    args = ["distill", str(run), "--time-limit", "1", "--samples", "40", "--rows", "100", "--components", "1"]
    code, line, printed = run_main(args, capsys)
    assert code in (0, None), line
    distilled = json.loads((run / "distilled" / "distilled.json").read_text())
    report = run / "distilled" / "distilled.md"
    assert report.is_file() and "| phi_v 3 | out1 |" in report.read_text()
    assert len(distilled["fitted_components"]) == 1 and len(distilled["edges"]) == 4 and len(distilled["nodes"]) == 3
    fitted = [c for e in distilled["edges"] for c in e["components"] if not c.get("held_constant")]
    assert len(fitted) == 4 and all({"expression", "latex", "complexity", "r2_fit", "r2_validation",
                                     "r2_extrapolation", "front"} <= set(c) for c in fitted)
    # RG's phi_v: theta_ref plus a fitted correction
    assert all(n["outputs"][0]["expression"].startswith(f"theta_ref{n['joint']} + (") for n in distilled["nodes"])
    assert set(distilled["layer_r2"]) == {"validation", "extrapolation"}
    code, line, _ = run_main(["test", "--distilled", str(run / "distilled" / "distilled.json"), "--split", "validation",
                              f"--trainer.logger.init_args.save_dir={tmp_path / 'tests'}",
                              "--trainer.enable_progress_bar=false"], capsys)
    assert code in (0, None), line


def test_bad_inputs(run, tmp_path, capsys, monkeypatch):
    empty = tmp_path / "empty"
    empty.mkdir()
    not_json = tmp_path / "distilled.json"
    not_json.write_text("{ no")
    foreign = tmp_path / "other.json"
    foreign.write_text(json.dumps({"format": 1}))
    cases = [
        (["distill", str(tmp_path / "missing")], "run folder"),
        (["distill", str(empty)], "holds no checkpoint (expected"),
        (["distill", str(run), "--library", "pysr"], "--library 'pysr': expected one of operon, gplearn"),
        (["distill", str(run), "--time-limit", "0"], "--time-limit must be > 0"),
        (["test", "--distilled", str(tmp_path / "none.json")], "does not exist"),
        (["test", "--distilled", str(not_json)], "is not JSON"),
        (["test", "--distilled", str(foreign)], "is not a distillation written by distill"),
        (["fit", "--config", "quickstart", "--distilled", str(reference_only(run))], "--distilled: fit trains"),
    ]
    if importlib.util.find_spec("pyoperon") is not None:  # else the missing library is what is said first
        cases.append((["distill", str(run), "--components", "7"], "--components 7: expected 1 to 6 (the message size)"))
    for args, fragment in cases:
        code, line, _ = run_main(args, capsys)
        assert code == 2, (args, line)
        assert fragment in line, (fragment, line)
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name: None if name == "gplearn" else real(name))
    code, line, _ = run_main(["distill", str(run), "--library", "gplearn"], capsys)
    assert code == 2 and 'install the extra: pip install -e ".[symbolic]"' in line
    assert not (run / "distilled" / "distilled.md").exists()  # nothing half-written


def test_an_interrupted_distillation_resumes_with_the_formulas_it_found(run, monkeypatch):
    from graphmatic_pl.symbolic import distill as module

    calls, interrupt = [], True

    class Interrupted(Exception):
        pass

    def fake_fit(X, y, names, keep, held, offset=None, **options):
        calls.append(names[0])
        if len(calls) == 3 and interrupt:
            raise Interrupted
        return {"expression": "0", "complexity": 1, "r2_fit": 1.0, "front": []}

    monkeypatch.setattr(module, "_fit", fake_fit)
    monkeypatch.setattr(module, "require", lambda library: None)
    with pytest.raises(Interrupted):
        module.distill(run, components=1, samples=20, progress=False)
    assert len(json.loads((module.output_folder(run) / module.PROGRESS).read_text())["formulas"]) == 2
    result = module.distill(run, components=1, samples=20, progress=False)
    assert len(calls) == 3 + (4 + 3 - 2)  # 4 edge types x 1 component + 3 joints, two of them found before
    module.write(result, run)
    out = module.output_folder(run)
    assert not (out / module.PROGRESS).exists() and (out / "distilled.json").is_file()
    calls.clear()
    interrupt = False
    module.distill(run, components=1, samples=20, seed=1, progress=False)  # other options: everything again
    assert len(calls) == 7


@pytest.fixture(scope="module")
def symbolic_fit(tmp_path_factory):
    """A tiny fit of ours-symbolic-3's design: DE, full graph, the rotation matrix, sincos, a 3-component message
    blind to the pose."""
    from tests.conftest import tiny_fit

    return tiny_fit(tmp_path_factory.mktemp("symbolic"), "--data.mode=de", "--data.connectivity=full",
                    "--data.orientation=matrix", "--model.target=sincos", "--model.message_size=3",
                    "--model.message_pose=false", "--model.pose_loss=1")


@pytest.mark.slow
@pytest.mark.skipif(importlib.util.find_spec("pyoperon") is None, reason="the symbolic extra is not installed")
def test_distill_compose_prints_one_expression_per_joint_and_test_evaluates_it(symbolic_fit, tmp_path, capsys):
    run = tmp_path / "quickstart" / "version_0"
    shutil.copytree(symbolic_fit, run)
    args = ["distill", str(run), "--time-limit", "1", "--samples", "40", "--rows", "100", "--components", "auto",
            "--shared-edges", "--compose"]
    code, line, printed = run_main(args, capsys)
    assert code in (0, None), line
    distilled = json.loads((run / "distilled" / "distilled.json").read_text())
    assert set(distilled["ik"]) == {"theta_1", "theta_2", "theta_3"}
    assert all(e["expression"].startswith("atan2(") and {"sin", "cos", "latex", "complexity"} <= set(e)
               for e in distilled["ik"].values())
    assert "theta_2 = atan2(" in printed and "LaTeX: \\theta_{2} = " in printed
    # shared phi_e: every edge's formula is the one shared formula in its own names
    shared = {c["shared"] for e in distilled["edges"] for c in e["components"] if "shared" in c}
    assert len(shared) == len(distilled["fitted_components"])
    # a second --compose reads the written distillation instead of distilling again
    code, _, printed = run_main(["distill", str(run), "--compose"], capsys)
    assert code in (0, None) and "composing" in printed
    # ... but not under other options' name
    code, line, _ = run_main(["distill", str(run), "--compose", "--time-limit", "5"], capsys)
    assert code == 2 and "--time-limit 5.0 (it has 1.0)" in line
    figures = {}
    for extra in ([], ["--composed=true"]):
        code, line, _ = run_main(["test", "--distilled", str(run / "distilled" / "distilled.json"), "--split",
                                  "extrapolation", *extra, f"--trainer.logger.init_args.save_dir={tmp_path / 't'}",
                                  "--trainer.enable_progress_bar=false"], capsys)
        assert code in (0, None), line
        name = "composed" if extra else "distilled"
        figures[name] = json.loads((run / "eval" / f"test-extrapolation-{name}" / "metrics.json").read_text())
    layer, composed = (figures[k]["extrapolation"] for k in ("distilled", "composed"))
    # the composed expressions are the layer's function (constants rounded to 6 significant digits)
    assert composed["pos_err_cm_mean"] == pytest.approx(layer["pos_err_cm_mean"], rel=1e-3, abs=1e-3)


def test_composed_needs_distilled(run, capsys):
    code, line, _ = run_main(["test", "--composed=true", "--config", str(run / "config.yaml")], capsys)
    assert code == 2 and "--composed" in line
