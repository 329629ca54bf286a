"""Symbolic regression backends: fronts, the selection rule, the one-line errors."""

import importlib.util
import math

import numpy as np
import pytest

from graphmatic_pl.errors import UserInputError
from graphmatic_pl.symbolic import regress
from graphmatic_pl.symbolic.regress import Candidate, r2_score, select


def test_r2_by_hand():
    y = np.array([1.0, 2.0, 3.0])
    assert r2_score(y, y) == 1.0
    assert r2_score(y, np.array([2.0, 2.0, 2.0])) == 0.0
    assert math.isclose(r2_score(y, np.array([1.0, 2.0, 4.0])), 1 - 1 / 2)
    assert r2_score(y, np.array([1.0, np.nan, 3.0])) == -math.inf


def _front():
    # complexity 1 .. 4; the drop of log MSE per unit of complexity: 3->5: log(10)/2, 5->9: log(100)/4, 9->15: small
    return [Candidate("c", 1, 0.0, 1.0), Candidate("a", 3, 0.9, 0.1), Candidate("b", 5, 0.99, 0.01),
            Candidate("d", 9, 0.9999, 0.0001), Candidate("e", 15, 0.99999, 0.00005)]


def test_the_knee_is_the_largest_drop_among_formulas_reaching_the_floor():
    front = _front()
    # drops: b from a: log(10)/2 = 1.15; d from b: log(100)/4 = 1.15 (tie: the simpler wins); e from d: log(2)/6
    assert select(front, r2_floor=0.99).text == "b"
    assert select(front, r2_floor=0.999).text == "d"  # b is below the floor now
    assert select(front, r2_floor=0.999999).text == "e"  # none reaches it: the most accurate
    assert select(front, rule="accurate").text == "e"
    with pytest.raises(UserInputError, match="selection rule"):
        select(front, rule="simplest")


def test_unknown_and_missing_libraries_are_one_line(monkeypatch):
    with pytest.raises(UserInputError, match="expected one of operon, gplearn"):
        regress.require("pysr")
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name: None if name == "pyoperon" else real(name))
    with pytest.raises(UserInputError, match=r'pyoperon \(or sympy\) is not installed; install the extra: pip install '
                                             r'-e "\.\[symbolic\]"'):
        regress.require("operon")


def test_a_constant_target_needs_no_search():
    pytest.importorskip("pyoperon")
    X = np.random.default_rng(0).normal(size=(50, 2))
    front = regress.pareto_front(X, np.full(50, 0.5), ["a", "b"], library="operon", time_limit=0.1)
    assert [c.text for c in front] == ["0.500000000000000"] and front[0].r2 == 1.0


def test_operon_finds_a_linear_law():
    pytest.importorskip("pyoperon")
    pytest.importorskip("sympy")
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, size=(500, 2))
    y = 2.0 * X[:, 0] - X[:, 1] + 0.5
    front = regress.pareto_front(X, y, ["u", "v"], library="operon", time_limit=2.0, seed=0)
    assert all(a.complexity < b.complexity and a.mse > b.mse for a, b in zip(front, front[1:]))
    best = select(front)
    assert best.r2 > 0.999, front
    assert np.allclose(regress.evaluate(best.text, ["u", "v"], X), y, atol=0.05)


def test_gplearn_recovers_atan2_exactly():
    pytest.importorskip("gplearn")
    sp = pytest.importorskip("sympy")
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, size=(500, 2))
    front = regress.pareto_front(X, np.arctan2(X[:, 1], X[:, 0]), ["u", "v"], library="gplearn", time_limit=3.0)
    best = select(front)
    u, v = sp.symbols("u v", real=True)
    assert best.r2 == pytest.approx(1.0, abs=1e-12)
    assert sp.simplify(sp.sympify(best.text, locals={"u": u, "v": v}) - sp.atan2(v, u)) == 0


def test_gplearn_programs_read_as_infix():
    pytest.importorskip("gplearn")
    from gplearn._program import _Program
    from gplearn.functions import _function_map

    program = _Program.__new__(_Program)
    program.program = [_function_map["add"], _function_map["mul"], 0, 1.5, regress._gplearn_atan2(), 1, 0]
    assert regress._gplearn_text(program, ["x", "y"]) == "((x * 1.5) + atan2(y, x))"


def test_the_linear_path_adds_the_variable_that_lowers_the_error_most():
    pytest.importorskip("sympy")
    rng = np.random.default_rng(0)
    X = rng.normal(size=(200, 3))
    y = 3.0 * X[:, 2] - X[:, 0] + 0.5
    first, second, third = regress.linear_path(X, y, ["a", "b", "c"])
    assert "c" in first and "a" not in first  # c explains most
    assert np.allclose(regress.evaluate(second, ["a", "b", "c"], X), y, atol=1e-12)  # then a: exact
    assert "b" in third


def test_the_library_path_finds_a_sparse_law_of_products_and_sines():
    pytest.importorskip("sympy")
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, size=(400, 3))  # u, v, yaw
    y = 0.7 * X[:, 0] * X[:, 1] - 2.0 * np.sin(X[:, 2]) + 0.1
    path = regress.library_path(X, y, ["u", "v", "yaw"], steps=4)
    assert np.allclose(regress.evaluate(path[1], ["u", "v", "yaw"], X), y, atol=1e-10)  # two terms: exact
    assert "u*v" in path[1] and "sin(yaw)" in path[1]


def test_an_exact_linear_fit_needs_no_search(monkeypatch):
    searched = []
    monkeypatch.setattr(regress, "require", lambda library: None)
    monkeypatch.setattr(regress, "_operon", lambda X, y, names, *args: searched.append(names) or ["x0*x1"])
    rng = np.random.default_rng(0)
    X = rng.normal(size=(200, 3))
    front = regress.pareto_front(X, 2 * X[:, 0] - 3 * X[:, 1] + 0.5, ["x0", "x1", "x2"])
    assert not searched and front[-1].r2 >= regress.EXACT_R2
    assert math.isclose(front[-1].mse, 0.0, abs_tol=1e-20)
    front = regress.pareto_front(X, X[:, 0] * X[:, 1], ["x0", "x1", "x2"])  # not linear: searched
    assert searched == [["x0", "x1", "x2"]] and front[-1].text == "x0*x1"
    # a line through too few rows fits any values: searched; and not at all where the caller says so
    regress.pareto_front(X[:20], rng.normal(size=20), ["x0", "x1", "x2"])
    regress.pareto_front(X, 2 * X[:, 0], ["x0", "x1", "x2"], shortcut=False)
    assert len(searched) == 3


def test_unknown_primitives_are_refused_in_one_line():
    regress.check_symbols(None)
    regress.check_symbols("add,sub,mul,div,constant,variable")
    with pytest.raises(UserInputError, match="--symbols add,frobnicate,variable: unknown frobnicate; expected"):
        regress.check_symbols("add,frobnicate,variable")
    with pytest.raises(UserInputError, match="with variable"):
        regress.check_symbols("add,constant")
