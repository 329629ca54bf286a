"""Symbolic expressions as text, sympy and batched torch: parse a regressor's formula, simplify it, evaluate it.

A distilled component is a function of named inputs (``x``, ``theta_ref2``, ``U1``, ``m3``, ...). It is kept as
text (``sympy.srepr``-free infix, what :func:`sympy.sstr` prints), parsed back with :func:`parse`, and
evaluated on tensors by :func:`to_torch`, a walk of the sympy tree into torch operations. ``sympy.lambdify``
has no torch printer in sympy 1.14, and a walk keeps every operation's meaning explicit (the protected
division and logarithm of the regressors are written out by the regressors' own formatters, see
:mod:`graphmatic_pl.symbolic.regress`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import torch
from torch import Tensor

__all__ = ["parse", "to_torch", "complexity", "latex", "simplify", "round_constants"]


def _sympy():
    import sympy

    return sympy


def parse(text: str, names: Sequence[str]):
    """The sympy expression of ``text``, a formula in the variables ``names`` (every other name is refused).

    Raises:
        ValueError: ``text`` is not a formula of ``names`` alone.
    """
    sp = _sympy()
    symbols = {name: sp.Symbol(name, real=True) for name in names}
    functions = {"sqrt": sp.sqrt, "exp": sp.exp, "log": sp.log, "sin": sp.sin, "cos": sp.cos, "tan": sp.tan,
                 "atan": sp.atan, "atan2": sp.atan2, "tanh": sp.tanh, "Abs": sp.Abs, "abs": sp.Abs, "pi": sp.pi,
                 "asin": sp.asin, "acos": sp.acos, "square": lambda v: v ** 2}
    try:
        expr = sp.sympify(text, locals={**symbols, **functions})
    except (sp.SympifyError, SyntaxError, TypeError) as err:
        raise ValueError(f"expression '{text}': not a formula ({type(err).__name__})") from None
    unknown = {str(s) for s in expr.free_symbols} - set(names)
    if unknown:
        raise ValueError(f"expression '{text}': unknown variables {', '.join(sorted(unknown))}")
    return expr


def simplify(expr):
    """A cheaper-to-read form of ``expr`` (sympy's ``simplify`` with a fallback to the expression itself when it
    does not shorten it)."""
    sp = _sympy()
    try:
        simpler = sp.simplify(expr)
    except Exception:  # sympy raises many kinds on odd trees; the original is still right
        return expr
    return simpler if sp.count_ops(simpler) <= sp.count_ops(expr) else expr


def round_constants(expr, digits: int = 3):
    """``expr`` with every float constant rounded to ``digits`` decimals (SRBench's test of a recovered formula)."""
    sp = _sympy()
    return expr.xreplace({n: sp.Float(round(float(n), digits)) for n in expr.atoms(sp.Float)})


def complexity(expr) -> int:
    """The number of nodes of ``expr``'s tree (operations, variables and constants), the complexity reported
    beside every distilled component."""
    sp = _sympy()
    return sum(1 for _ in sp.preorder_traversal(expr))


def latex(expr) -> str:
    return _sympy().latex(expr)


def to_torch(expr, names: Sequence[str]) -> Callable[[Tensor], Tensor]:
    """A function of a tensor ``(..., len(names))``, column k being ``names[k]``, that evaluates ``expr`` in the
    tensor's dtype: ``(...)``.

    Supported: numbers, ``+``, ``*``, powers, ``sqrt``, ``exp``, ``log``, ``sin``, ``cos``, ``tan``, ``atan``,
    ``atan2``, ``asin``, ``acos``, ``tanh``, ``Abs``, ``pi``; anything else raises ``ValueError`` naming it.
    """
    sp = _sympy()
    column = {name: k for k, name in enumerate(names)}
    unary = {sp.sin: torch.sin, sp.cos: torch.cos, sp.tan: torch.tan, sp.exp: torch.exp, sp.log: torch.log,
             sp.atan: torch.atan, sp.asin: torch.asin, sp.acos: torch.acos, sp.tanh: torch.tanh, sp.Abs: torch.abs}

    def build(node) -> Callable[[Tensor], Tensor | float]:
        if node.is_Symbol:
            if str(node) not in column:
                raise ValueError(f"variable {node} is not an input ({', '.join(names)})")
            k = column[str(node)]
            return lambda v: v[..., k]
        if node is sp.pi:
            return lambda v: math.pi
        if node.is_Number:
            value = float(node)
            return lambda v: value
        parts = [build(arg) for arg in node.args]
        if node.is_Add:
            return lambda v: _fold(parts, v, lambda a, b: a + b)
        if node.is_Mul:
            return lambda v: _fold(parts, v, lambda a, b: a * b)
        if node.is_Pow:
            base, exponent = parts
            if node.args[1] == sp.Rational(1, 2):
                return lambda v: torch.sqrt(_tensor(base(v), v))
            if node.args[1].is_Integer:
                power = int(node.args[1])
                return lambda v: _tensor(base(v), v) ** power
            return lambda v: torch.pow(_tensor(base(v), v), exponent(v))
        if node.func is sp.atan2:
            y, x = parts
            return lambda v: torch.atan2(_tensor(y(v), v), _tensor(x(v), v))
        if node.func in unary:
            op, (arg,) = unary[node.func], parts
            return lambda v: op(_tensor(arg(v), v))
        raise ValueError(f"expression {expr}: the operation {node.func.__name__} has no torch counterpart here")

    evaluate = build(expr)
    return lambda v: _tensor(evaluate(v), v)


def _tensor(value: Tensor | float, like: Tensor) -> Tensor:
    if isinstance(value, Tensor):
        return value
    return torch.full(like.shape[:-1], value, dtype=like.dtype, device=like.device)


def _fold(parts, v: Tensor, op) -> Tensor | float:
    out = parts[0](v)
    for part in parts[1:]:
        out = op(out, part(v))
    return out
