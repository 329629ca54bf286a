"""``distill`` and ``test --distilled`` from the command line: a small run distilled in seconds, the distilled model
tested as any model, and the bad inputs as one line each."""

import importlib.util
import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from graphmatic_pl.data.features import edge_template
from graphmatic_pl.errors import UserInputError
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
        (["distill", str(run), "--max-length", "1"], "--max-length >= 2"),
        (["distill", str(run), "--restarts", "0"], "--restarts >= 1"),
        (["distill", str(run), "--library", "gplearn", "--symbols", "add,variable"], "--symbols: Operon's primitives"),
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


@pytest.mark.parametrize("node_target", ["teacher", "truth"])
def test_phi_v_fits_the_teacher_or_the_true_angles_with_restarts_until_exact(run, monkeypatch, node_target):
    from graphmatic_pl.symbolic import distill as module
    from graphmatic_pl.symbolic.regress import Candidate

    recorded, searches = [], []
    real_record = module.record
    monkeypatch.setattr(module, "record", lambda *args: recorded.append(real_record(*args)) or recorded[-1])
    monkeypatch.setattr(module, "require", lambda library: None)
    # every third search finds "1", a formula that fits to round-off on every split (as the fakes score it)
    monkeypatch.setattr(module, "evaluate", lambda text, names, X: np.full(len(X), float(text == "1")))
    monkeypatch.setattr(module, "r2_score", lambda y, predicted: 1.0 if predicted.all() else 0.5)

    def fake_front(X, y, names, *, seed, max_length, symbols, **options):
        searches.append((list(names), y.copy(), seed, max_length, symbols))
        exact = len(searches) % 3 == 0
        return [Candidate("1" if exact else "0", 1, 1.0 if exact else 0.5, 0.0 if exact else 1.0)]

    monkeypatch.setattr(module, "pareto_front", fake_front)
    result = module.distill(run, components=1, samples=20, progress=False, node_target=node_target, restarts=5,
                            symbols="add,mul,variable", max_length=60)
    fit = recorded[0]  # the early-stop split's records: the fit rows (20 graphs, fewer than --rows: all, in order)
    nodes = searches[-9:]  # phi_e's 4 edge types first, then phi_v's 3 joints, each searched 3 times
    assert result["options"]["node_target"] == node_target and result["options"]["restarts"] == 5
    assert {s[3:] for s in searches} == {(60, "add,mul,variable")}
    # a search runs again with the next seed until one fits to round-off: seeds 0, 1, 2, then again from 0
    assert [s[2] for s in searches[:6]] == [0, 1, 2, 0, 1, 2]
    assert [(e["outputs"][0]["searches"], e["outputs"][0]["exact_fit"]) for e in result["nodes"]] == [(3, True)] * 3
    for j in range(3):
        theta_ref = fit.node_inputs[:, j, fit.node_names[j].index(f"theta_ref{j + 1}")]
        values = fit.truths if node_target == "truth" else fit.outputs
        # RG's angle: the correction to theta_ref is what is fitted
        np.testing.assert_array_equal(nodes[3 * j][1], (values[:, j, 0] - theta_ref).numpy())
    assert not torch.allclose(fit.truths, fit.outputs)
    with pytest.raises(UserInputError, match="--symbols add,sine,variable: unknown sine"):
        module.distill(run, components=1, samples=20, progress=False, symbols="add,sine,variable")


def test_a_formula_is_exact_only_where_it_also_fits_the_validation_arms(monkeypatch):
    """A formula that fits the fit rows to round-off but not the validation split's (it interpolates the training
    arms) is not kept as exact, and the search goes on; one that fits both is kept, the simplest such."""
    from graphmatic_pl.symbolic import distill as module
    from graphmatic_pl.symbolic.regress import Candidate

    rng = np.random.default_rng(0)
    X, held_x = torch.as_tensor(rng.normal(size=(300, 2))), torch.as_tensor(rng.normal(size=(300, 2)))
    seeds = []

    def fake_front(X, y, names, *, seed, **options):
        seeds.append(seed)
        return [Candidate("x0", 1, 0.5, 1.0), Candidate("2*x0", 3, 1.0, 1e-30),
                Candidate("2*x0 + 0*x1", 5, 1.0, 0.0)]

    monkeypatch.setattr(module, "pareto_front", fake_front)
    options = dict(library="operon", time_limit=1, seed=7, rows=1000, rule="accurate", r2_floor=0.99, restarts=3)
    y = 2 * X[:, 0]
    entry = module._fit(X, y, ["x0", "x1"], [0, 1], {"validation": (held_x, 2 * held_x[:, 0])}, **options)
    assert (entry["expression"], entry["exact_fit"], entry["searches"], seeds) == ("2*x0", True, 1, [7])
    bent = 2 * held_x[:, 0] + 0.1 * held_x[:, 1] ** 2  # other arms, where the law is not 2 x0
    entry = module._fit(X, y, ["x0", "x1"], [0, 1], {"validation": (held_x, bent)}, **options)
    assert (entry["exact_fit"], entry["searches"], seeds[1:]) == (False, 3, [7, 8, 9])
    assert entry["expression"] == "2*x0 + 0*x1" and entry["r2_validation"] < 0.999  # --select accurate's pick


@pytest.mark.slow
def test_a_fit_with_messages_linear_in_the_lengths_distils_phi_e_exactly_and_theta_1_against_the_truth(
        tmp_path, capsys):
    """From the command line, on a tiny fit (two epochs: far from IK): phi_e's messages are linear in the lengths
    whatever the weights, so every phi_e formula is a least-squares line that fits to round-off with no search; and
    fitted to the true angles, joint 1's sine and cosine are r13 and -r23 exactly, however poor the teacher."""
    from tests.conftest import tiny_fit

    # five training arms (two would leave their lengths collinear, and a line through them no law)
    run = tiny_fit(tmp_path, "--data.mode=de", "--data.connectivity=full", "--data.orientation=matrix",
                   "--data.configs=6", "--model.target=sincos", "--model.message_size=2",
                   "--model.message_pose=false", "--model.message_lengths=linear", "--model.pose_loss=1")
    args = ["distill", str(run), "--time-limit", "1", "--samples", "60", "--rows", "200", "--node-target", "truth",
            "--restarts", "2", "--symbols", "add,sub,mul,div,constant,variable", "--compose"]
    code, line, _ = run_main(args, capsys)
    assert code in (0, None), line
    distilled = json.loads((run / "distilled" / "distilled.json").read_text())
    assert distilled["options"]["node_target"] == "truth" and distilled["options"]["restarts"] == 2
    import sympy

    for edge in distilled["edges"]:  # every message a line in the edge's two lengths, found in one search
        lengths = {sympy.Symbol(f"U{edge['sender']}"), sympy.Symbol(f"U{edge['receiver']}")}
        for c in edge["components"]:
            assert c["exact_fit"] and c["searches"] == 1, c["expression"]
            line = sympy.sympify(c["expression"])
            # the greedy least-squares path may take in a pose column first; its weight is then round-off
            assert all(abs(float(line.diff(v))) < 1e-8 for v in line.free_symbols - lengths), c["expression"]
            assert any(abs(float(line.diff(v))) > 1e-3 for v in line.free_symbols & lengths), c["expression"]
    first = distilled["nodes"][0]["outputs"]
    assert all(o["exact_fit"] for o in first)
    from graphmatic_pl.symbolic.exact import rational_constants

    r13, r23 = sympy.symbols("r13 r23")
    theta_1 = distilled["ik"]["theta_1"]  # its constants to 3 decimals: the law itself
    assert rational_constants(sympy.sympify(theta_1["sin"]), 3) == r13
    assert rational_constants(sympy.sympify(theta_1["cos"]), 3) == -r23
    code, line, _ = run_main(["distill", str(run), "--compose", "--node-target", "teacher"], capsys)
    assert code == 2 and "--node-target teacher (it has truth)" in line


def test_a_law_in_float32_records_fits_to_round_off_at_float32s_precision(monkeypatch):
    """Records are float32: a message that varies little around a large value cannot reach a float64 fit's R² however
    exact its formula; its error within 8 float32 ulps of the target's size counts as round-off, a wrong one's
    does not."""
    from graphmatic_pl.symbolic import distill as module
    from graphmatic_pl.symbolic import regress

    rng = np.random.default_rng(1)
    X = torch.as_tensor(rng.normal(size=(400, 1)))
    y = (100.0 + 1e-3 * X[:, 0]).float().double()  # a law, recorded in float32
    texts = ["100", "100 + 0.001*x0", "100 + 0.001*x0 + 1e-4*x0**2"]

    def fake_front(X, y, names, **options):
        return [regress._score(t, names, X, y) for t in texts]

    monkeypatch.setattr(module, "pareto_front", fake_front)
    options = dict(library="operon", time_limit=1, seed=0, rows=1000, rule="accurate", r2_floor=0.99)
    held = {"validation": (X, y)}
    entry = module._fit(X, y, ["x0"], [0], held, **options)
    assert entry["r2_fit"] < module.EXACT_R2  # float64's measure cannot see the law here
    assert entry["exact_fit"] and entry["expression"] == regress._score(texts[1], ["x0"], X.numpy(), y.numpy()).text
    texts[1] = "100 + 0.0005*x0"  # half the slope: an error of 5e-4, over 8 ulps of 100 (9.5e-5)
    entry = module._fit(X, y, ["x0"], [0], held, **options)
    assert not entry["exact_fit"]
    texts[1] = "100 + 0.001*x0"  # the law, but validation arms whose target is constant (R² 0 by convention)
    entry = module._fit(X, y, ["x0"], [0], {"validation": (X, torch.full_like(y, 0.5))}, **options)
    assert not entry["exact_fit"] and entry["exact_judged_on"] == ["fit", "validation"]
    entry = module._fit(X, y, ["x0"], [0], {}, **options)  # no validation split: the fit rows alone judge
    assert entry["exact_fit"] and entry["exact_judged_on"] == ["fit"]


def test_compose_of_a_distillation_written_before_an_option_existed_compares_with_what_it_ran(tmp_path, capsys):
    """A distilled.json without node_target (the committed m3-links, fitted to its teacher) is not composed under
    --node-target truth's name; the option as it ran (teacher) is accepted."""
    run = tmp_path / "m3-links"
    shutil.copytree(Path(__file__).resolve().parents[2] / "docs" / "symbolic" / "runs" / "m3-links", run)
    assert "node_target" not in json.loads((run / "distilled" / "distilled.json").read_text())["options"]
    for option, held in (("--node-target=truth", "teacher"), ("--restarts=3", "1"), ("--max-length=60", "40")):
        code, line, _ = run_main(["distill", str(run), "--compose", option], capsys)
        assert code == 2 and f"{option.replace('=', ' ')} (it has {held})" in line, line
    code, line, printed = run_main(["distill", str(run), "--compose", "--node-target", "teacher"], capsys)
    assert code in (0, None), line
    assert "constants rounded: atan2(r13, -r23) (complexity 5)" in printed  # theta_1, exact after rounding
