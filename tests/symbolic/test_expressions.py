"""Expressions: text -> sympy -> batched torch gives sympy's own numbers."""

import math

import pytest
import torch

sp = pytest.importorskip("sympy")

from graphmatic_pl.symbolic import expressions  # noqa: E402

NAMES = ["x", "y", "theta_ref1", "U2"]
TEXTS = [
    "x*y + 2",
    "atan2(y, x) + pi",
    "sqrt(x**2 + y**2) - U2",
    "theta_ref1 + 0.25*sin(3*x)/(1 + y**2)",
    "Abs(x - y)**1.5 + exp(-U2) * cos(theta_ref1)",
    "atan(x / U2) - tanh(y)",
    "3.5",
]


@pytest.mark.parametrize("text", TEXTS)
def test_torch_evaluation_equals_sympys_own(text):
    torch.manual_seed(0)
    values = torch.rand(64, len(NAMES), dtype=torch.float64) * 2 - 1
    values[:, 3] = values[:, 3].abs() + 0.1  # U2 > 0
    expr = expressions.parse(text, NAMES)
    got = expressions.to_torch(expr, NAMES)(values)
    symbols = [sp.Symbol(n, real=True) for n in NAMES]
    numeric = sp.lambdify(symbols, expr, modules="math")
    want = torch.tensor([float(numeric(*row)) for row in values.tolist()], dtype=torch.float64)
    assert got.shape == (64,)
    torch.testing.assert_close(got, want, rtol=1e-12, atol=1e-12)


def test_evaluation_keeps_leading_dimensions_and_dtype():
    f = expressions.to_torch(expressions.parse("x - 2*y", ["x", "y"]), ["x", "y"])
    values = torch.arange(24, dtype=torch.float32).reshape(3, 4, 2)
    out = f(values)
    assert out.dtype == torch.float32 and out.shape == (3, 4)
    torch.testing.assert_close(out, values[..., 0] - 2 * values[..., 1])


def test_a_formula_of_other_names_is_refused():
    with pytest.raises(ValueError, match="unknown variables z"):
        expressions.parse("x + z", ["x", "y"])
    with pytest.raises(ValueError, match="not a formula"):
        expressions.parse("x +* (", ["x"])


def test_complexity_counts_every_node():
    x, y = sp.symbols("x y")
    assert expressions.complexity(x * y + 2) == 5  # Add(Mul(x, y), 2)
    assert expressions.complexity(sp.atan2(y, x)) == 3


def test_rounding_constants_to_three_decimals():
    x = sp.Symbol("x")
    rounded = expressions.round_constants(1.00049 * x + 0.12345)
    assert rounded == sp.Float(1.0) * x + sp.Float(0.123)
    assert math.isclose(float(rounded.subs(x, 2)), 2.123)
