"""Exact IK expressions: compose a distilled layer into one expression per joint, and check an expression against
the arm's kinematics, symbolically and to round-off.

An IK expression of joint j is ``theta_j = atan2(s_j, c_j)``, ``s_j`` and ``c_j`` expressions of the graph's named
inputs (the pose ``x, y, z`` and its orientation, the link lengths ``U_1 .. U_n``; :data:`POSE_NAMES`), in the units
of the dataset files: metres, radians, the pose in the chain's base frame.

*Equivalent to the closed form* is decided without writing the closed form into the package: an expression is the
arm's IK exactly when it inverts the forward kinematics, ``IK(FK(theta, U), U) = theta`` for every joint angle and
link length. :func:`inverts_fk` substitutes the family's symbolic forward kinematics (:func:`symbolic_fk`, the D-H
product in sympy) for the pose and asks sympy whether ``s_j cos(theta_j) - c_j sin(theta_j)`` simplifies to 0 (the
angle of ``(c_j, s_j)`` is theta_j up to the half-turn, which :func:`recovery` then rules out on samples). The closed
form satisfies the same identity, so an expression that passes it equals the closed form on every pose the arm
reaches. Expressions in the rotation matrix's entries are polynomial after the substitution, and sympy decides them;
Euler angles and quaternions enter FK through ``atan2`` and square roots, where only the sampled check
(:func:`angle_errors`, float64 ``lambdify``) applies.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor

from graphmatic_pl.errors import UserInputError

__all__ = ["ANGLE_ATOL", "POSE_NAMES", "wrap", "composable", "symbolic_fk", "inverts_fk", "angle_errors",
           "rational_constants", "recovery", "compose", "ComposedConv", "length_name"]

#: Wrapped angle error (rad) below which an expression counts as exact on samples (issue 23's bar).
ANGLE_ATOL = 1e-6
#: The pose's names, by orientation input (:func:`graphmatic_pl.symbolic.record.node_feature_names`).
POSE_NAMES = {"rpy": ["x", "y", "z", "roll", "pitch", "yaw"], "quaternion": ["x", "y", "z", "qw", "qx", "qy", "qz"],
              "matrix": ["x", "y", "z", *[f"r{i}{j}" for i in range(1, 4) for j in range(1, 4)]]}


def length_name(joint: int) -> str:
    """The name of joint ``joint``'s (1-based) link length in an IK expression: ``U_1``, ``U_2``, ..."""
    return f"U_{joint}"


def wrap(angle):
    """``angle`` wrapped into [-pi, pi) (numpy or torch)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


def _sympy():
    import sympy

    return sympy


def symbolic_fk(family) -> tuple[list, list, dict[str, Any]]:
    """The forward kinematics of a :class:`~graphmatic_pl.kinematics.family.Family` in sympy.

    Returns:
        ``(theta, lengths, pose)``: the joint-angle symbols ``theta_1 ..``, the link-length symbols ``U_1 ..`` and
        ``{"x": .., "y": .., "z": .., "r11": .., .., "r33": ..}``, the pose of the chain's last D-H frame in its frame
        0 as expressions of them, as the datasets store it (standard D-H rows ``Rz(theta + theta_off) Tz(d) Tx(a)
        Rx(alpha)``, without the family's base and tool frames, which only the robot frame of ``solve --frame robot``
        adds; the length of a row is its ``a``, its ``d``, or both scaled, as
        :meth:`~graphmatic_pl.kinematics.family.Family.dh_table` builds it).
    """
    sp = _sympy()
    if family.prismatic is not None:
        raise UserInputError(f"family '{family.name}': the exact laws here are of revolute joints, and joint "
                             f"{int(family.prismatic.argmax()) + 1} slides (prismatic)")
    theta = sp.symbols(f"theta_1:{family.dof + 1}", real=True)
    lengths = [sp.Symbol(length_name(k + 1), positive=True) for k in range(family.dof)]

    def number(v: float):
        return sp.nsimplify(v, [sp.pi], tolerance=1e-12, rational=False)

    def trig(angle: float):  # exact sine and cosine of a table angle (90 deg gives 1 and 0, not 6e-17)
        a = sp.nsimplify(angle / math.pi, tolerance=1e-12) * sp.pi
        return sp.cos(a), sp.sin(a)

    transform = sp.eye(4)
    for k, joint in enumerate(family.joints):
        u = lengths[k]
        if joint.length == "a":
            a, d = u, number(joint.d[0])
        elif joint.length == "d":
            a, d = number(joint.a[0]), u
        else:
            nominal = joint.nominal_length
            a, d = (number(joint.a[0] / nominal) * u, number(joint.d[0] / nominal) * u) if nominal else (0, 0)
        ct, st = sp.cos(theta[k] + number(joint.theta_off)), sp.sin(theta[k] + number(joint.theta_off))
        ca, sa = trig(joint.alpha)
        transform = transform * sp.Matrix([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st],
                                           [0, sa, ca, d], [0, 0, 0, 1]])
    pose = {"x": transform[0, 3], "y": transform[1, 3], "z": transform[2, 3]}
    pose.update({f"r{i + 1}{j + 1}": transform[i, j] for i in range(3) for j in range(3)})
    return list(theta), lengths, pose


def inverts_fk(sin_expr, cos_expr, joint: int, family, fk=None) -> bool:
    """Whether ``atan2(sin_expr, cos_expr)`` is joint ``joint``'s (1-based) angle on every pose of ``family``'s arms
    up to a half-turn, symbolically: ``sin_expr cos(theta_j) - cos_expr sin(theta_j)`` simplifies to 0 once the pose
    is the symbolic forward kinematics (:func:`symbolic_fk`, or ``fk`` as it returns). Expressions of Euler angles or
    quaternions are not decided here (``False``)."""
    sp = _sympy()
    theta, lengths, pose = fk or symbolic_fk(family)
    names = {str(s) for s in (sin_expr.free_symbols | cos_expr.free_symbols)}
    allowed = set(pose) | {str(u) for u in lengths}
    if not names <= allowed:
        return False
    values = {sp.Symbol(n, real=True): pose[n] for n in pose}
    values.update({sp.Symbol(str(u), real=True): u for u in lengths})
    values.update({sp.Symbol(str(u), positive=True): u for u in lengths})
    t = theta[joint - 1]
    residual = sin_expr.xreplace(values) * sp.cos(t) - cos_expr.xreplace(values) * sp.sin(t)
    try:
        simplified = sp.simplify(sp.expand_trig(sp.expand(residual)))
        if simplified != 0:
            simplified = sp.simplify(sp.trigsimp(sp.expand(sp.expand_trig(simplified))))
    except Exception:  # sympy raises many kinds on odd trees; undecided counts as not shown
        return False
    return simplified == 0


def rational_constants(expr, digits: int = 3):
    """``expr`` with every float constant made exact: the simplest of a small fraction or a fraction of ``sqrt(2)``
    or ``sqrt(3)`` (denominator up to 12) within a twentieth of a unit of its ``digits``-th decimal (0.86603 is
    sqrt(3)/2, the cosine of a 30 degree offset), else the constant rounded to ``digits`` decimals (SRBench's
    test of a recovered formula, extended to the constants a D-H table's angles put into a closed form), so that
    sympy's simplification is exact."""
    sp = _sympy()
    tolerance = 0.5 * 10 ** -digits

    def snap(value: float):
        # p / q * r with q <= 12 and r in (1, sqrt 2, sqrt 3), the smallest q (then r) within a tenth of the rounding's
        # tolerance (a constant fitted to round-off lands there; a fraction that only rounds to the value does not)
        for q in range(1, 13):
            for radical in (1, 2, 3):
                root = math.sqrt(radical)
                p = round(value * q / root)
                if abs(p * root / q - value) <= tolerance / 10:
                    return sp.Rational(p, q) * (sp.sqrt(radical) if radical > 1 else 1)
        return sp.Rational(round(value, digits)).limit_denominator(10 ** digits)

    return expr.xreplace({n: snap(float(n)) for n in expr.atoms(sp.Float)})


def angle_errors(sin_expr, cos_expr, values: Mapping[str, np.ndarray], theta: np.ndarray) -> np.ndarray:
    """|wrapped(atan2(sin_expr, cos_expr) - theta)| (rad) on samples, in float64 by sympy's ``lambdify`` (numpy).

    Args:
        values: every variable of the expressions by name, (N,) arrays.
        theta: (N,) the true angles.
    """
    angle = _evaluate(_sympy().atan2(sin_expr, cos_expr), values, np.shape(theta))
    error = np.abs(wrap(angle - np.asarray(theta, dtype=np.float64)))
    return np.where(np.isfinite(error), error, np.inf)


def _evaluate(expr, values: Mapping[str, np.ndarray], shape: tuple[int, ...]) -> np.ndarray:
    """``expr`` on samples (its variables by name in ``values``), in float64 by sympy's ``lambdify`` (numpy),
    broadcast to ``shape`` (a constant expression included); a domain error gives a non-finite value, not a warning."""
    symbols = sorted(expr.free_symbols, key=str)
    function = _sympy().lambdify(symbols, expr, "numpy")
    with np.errstate(all="ignore"):
        out = function(*[np.asarray(values[str(v)], dtype=np.float64) for v in symbols])
    return np.broadcast_to(np.asarray(out, dtype=np.float64), shape)


def _residual_vanishes(sin_expr, cos_expr, values: Mapping[str, np.ndarray], theta: np.ndarray,
                       tolerance: float = 1e-7) -> bool:
    """Whether ``(s cos(theta) - c sin(theta)) / |(s, c)|`` is 0 on samples, to ``tolerance`` (float64)."""
    if not {str(v) for v in sin_expr.free_symbols | cos_expr.free_symbols} <= set(values):
        return True  # not decidable on these samples: leave it to sympy
    s, c = (_evaluate(e, values, np.shape(theta)) for e in (sin_expr, cos_expr))
    with np.errstate(all="ignore"):
        residual = np.abs(s * np.cos(theta) - c * np.sin(theta)) / np.hypot(s, c)
    return bool(np.all(np.isfinite(residual)) and residual.max(initial=0.0) <= tolerance)


def rounded_sides(sin_expr, cos_expr, digits: int = 3):
    """``(sin_expr, cos_expr)``, each made one normalised fraction (:func:`_normalised`) with its constants exact
    (:func:`rational_constants`), less the positive factor their denominators share (:func:`_shared_positive`): the
    form :func:`recovery` judges, as ``atan2`` of the two."""
    s, c = (rational_constants(_normalised(e), digits) for e in (sin_expr, cos_expr))
    return _shared_positive(s, c)


def _shared_positive(s, c):
    """The simplest (fewest nodes) of ``(s, c)`` and ``(s g, c g)`` for the positive factors ``g`` the two sides
    share: ``atan2(s g, c g) = atan2(s, c)`` for ``g > 0``. ``g`` is the denominators' common factor where it is
    positive for every positive link length ``U_i``, the numerators' common positive number, or both. A sine and a
    cosine fitted as themselves both divide by the length that normalises them (dof3's theta_3 is ``atan2(A / U_2,
    B / U_2)``), which the angle does not need. A factor of unknown sign (a rotation entry) is kept, since it would
    turn the angle by a half-turn where it is negative, and so is a symbolic factor of the numerators (it may
    vanish)."""
    from graphmatic_pl.symbolic.expressions import complexity

    sp = _sympy()
    (ns, ds), (nc, dc) = sp.fraction(s), sp.fraction(c)
    try:
        shared = sp.gcd(ds, dc)
        # the numerators' common factor where it is a positive number (a symbol they share is real, never known
        # positive: it may vanish), times the rational content the two quotients still share (the gcd of
        # polynomials over the rationals leaves out a common rational factor)
        number = sp.gcd(ns, nc)
        number = number if number.is_number and number.is_positive else sp.Integer(1)
        number *= sp.gcd(sp.expand(ns / number).as_content_primitive()[0],
                         sp.expand(nc / number).as_content_primitive()[0])
    except Exception:  # sympy's polynomial gcd raises several kinds on trees it cannot read as polynomials
        return s, c
    lengths = {u: sp.Symbol(str(u), positive=True) for u in shared.free_symbols if re.fullmatch(r"U_\d+", str(u))}
    shared = shared if shared.xreplace(lengths).is_positive else sp.Integer(1)
    number = number if number.is_positive else sp.Integer(1)
    forms = [(s, c)]
    for g_num, g_den in ((1, shared), (number, 1), (number, shared)):
        if g_num != 1 or g_den != 1:
            forms.append((sp.expand(ns / g_num) / sp.cancel(ds / g_den), sp.expand(nc / g_num) / sp.cancel(dc / g_den)))
    return min(forms, key=lambda f: complexity(sp.atan2(*f)))  # the first of the simplest: unchanged on a tie


def _normalised(expr):
    """``expr`` as one fraction whose denominator's largest coefficient is 1, numerator and denominator expanded: a
    regressor's ``(54.59 a) / (54.59 b)`` becomes ``1.0000 a / b``, so that rounding the constants then compares
    like with like."""
    sp = _sympy()
    try:
        numerator, denominator = sp.fraction(sp.together(sp.expand(expr)))
        numerator, denominator = sp.expand(numerator), sp.expand(denominator)
        coefficients = [abs(float(v)) for v in denominator.as_coefficients_dict().values() if v.is_number]
    except (TypeError, ValueError):  # odd trees (atan, sin of sums): left as they are
        return expr
    if not coefficients or max(coefficients) == 0:
        return expr
    scale = sp.Float(max(coefficients))
    return sp.expand(numerator / scale) / sp.expand(denominator / scale)


def recovery(sin_expr, cos_expr, joint: int, family, samples: Mapping[str, tuple[Mapping[str, np.ndarray],
             np.ndarray]], *, digits: int = 3, fk=None) -> dict[str, Any]:
    """How exactly ``atan2(sin_expr, cos_expr)`` recovers joint ``joint``'s (1-based) IK.

    Args:
        samples: per split, ``(values, theta)`` as :func:`angle_errors` takes them (``theta`` (N,), or (N, n), of
            which joint ``joint``'s column is taken).
        digits: decimals the constants are rounded to first (:func:`rational_constants`).

    Returns:
        ``expression`` (the rounded ``atan2``, text), ``latex``, ``complexity`` (its tree's nodes), ``inverts_fk``
        (:func:`inverts_fk` of the rounded expressions), ``max_error_<split>`` (rad, of the rounded expressions),
        ``exact`` (``inverts_fk`` and every split's error below :data:`ANGLE_ATOL`) and ``within_atol`` (the errors
        alone, the test for expressions sympy cannot decide).
    """
    from graphmatic_pl.symbolic import expressions

    samples = {split: (values, theta[:, joint - 1] if np.ndim(theta) == 2 else theta)
               for split, (values, theta) in samples.items()}
    sp = _sympy()
    s, c = rounded_sides(sin_expr, cos_expr, digits)
    angle = sp.atan2(s, c)
    out: dict[str, Any] = {"expression": str(angle), "latex": sp.latex(angle),
                           "complexity": expressions.complexity(angle)}
    # A counterexample first: where s cos(theta_j) - c sin(theta_j) is not 0 on a sample, the identity fails and
    # sympy is not asked (its simplification of a composed expression of hundreds of nodes takes minutes or more).
    values, theta = next(iter(samples.values())) if samples else ({}, None)
    if theta is not None and not _residual_vanishes(s, c, values, theta):
        out["inverts_fk"] = False
    else:
        out["inverts_fk"] = bool(inverts_fk(s, c, joint, family, fk))
    within = True
    for split, (values, theta) in samples.items():
        error = float(angle_errors(s, c, values, theta).max(initial=0.0))
        out[f"max_error_{split}"] = error
        # the expression as given, before rounding: what a formula that is no law is worth as an approximation
        out[f"max_error_unrounded_{split}"] = float(angle_errors(sin_expr, cos_expr, values, theta).max(initial=0.0))
        within = within and error < ANGLE_ATOL
    out["within_atol"] = within
    out["exact"] = out["inverts_fk"] and within
    return out


# --- composition of a distilled layer ------------------------------------------------------------------------


def composable(settings: Mapping[str, Any], target: str) -> str | None:
    """Why a layer of these data ``settings`` and ``target`` has no IK expressions to compose, or ``None``."""
    if settings["mode"] != "de":
        return "an RG layer refines theta_ref: only a DE layer is an IK of the pose alone"
    if target not in ("sincos", "angle"):
        return f"target '{target}': expected sincos or angle"
    return None


def _named(name: str) -> str:
    """A recorded input's name in an IK expression: link lengths ``U3`` become ``U_3``; the pose keeps its own."""
    if name.startswith("U") and name[1:].isdigit():
        return length_name(int(name[1:]))
    return name


def _table_value(value: float):
    """A recorded constant as sympy: a multiple of 15 degrees where it is one to float32 precision (the D-H tables'
    alpha and theta_off, recorded as float32: cos(float32(pi / 2)) is -4.4e-8, not 0), else the number."""
    sp = _sympy()
    steps = round(value / (math.pi / 12))
    if abs(value - steps * math.pi / 12) <= 1e-6 * max(1.0, abs(value)):
        return sp.pi * sp.Rational(steps, 12)
    return sp.Float(value)


#: Operations above which a composed expression is only expanded, not simplified: sympy's simplify of a composition
#: of a few hundred operations, or of fewer with sines and arctangents of sums in it, takes minutes to hours (its
#: trigsimp factors polynomials; seen on the 2- and 3-component distillations of docs/symbolic.md).
SIMPLIFY_OPS = 120


def _tidy(expr):
    """``expr`` expanded, and simplified by sympy where that is cheap: at most :data:`SIMPLIFY_OPS` operations and
    no trigonometric function of a non-symbol."""
    from graphmatic_pl.symbolic import expressions

    sp = _sympy()
    expanded = sp.expand(expr)
    trig = any(not f.args[0].is_Symbol for f in expanded.atoms(sp.sin, sp.cos, sp.tan, sp.atan, sp.atan2))
    return expressions.simplify(expanded) if sp.count_ops(expanded) <= SIMPLIFY_OPS and not trig else expanded


def compose(distilled: Mapping[str, Any], *, digits: int | None = 6) -> dict[str, dict[str, Any]]:
    """One expression per joint of a distilled DE layer (``distilled.json``'s content): every message component of
    every edge into the joint substituted into its phi_v formulas, the inputs fixed per joint (``theta_off``,
    ``alpha``: :func:`graphmatic_pl.symbolic.distill.distill` records them under ``constants``) replaced by their
    values, the link lengths renamed ``U_1 .. U_n``, simplified by sympy.

    Args:
        digits: significant digits the constants are rounded to before simplifying (``None``: kept).

    Returns:
        ``{"theta_1": {"expression", "latex", "sin", "cos", "complexity"}, ...}``: ``expression`` is ``atan2(sin,
        cos)`` for the ``sincos`` target and the angle itself for ``angle``; the values are text (sympy's ``sstr``).

    Raises:
        ValueError: an RG layer (its output depends on theta_ref, no IK of the pose alone) or another target.
    """
    from graphmatic_pl.symbolic import expressions

    sp = _sympy()
    target = distilled["target"]
    if (why := composable(distilled["settings"], target)) is not None:
        raise ValueError(f"compose: {why}")
    if "constants" not in distilled:
        raise ValueError("compose: the distillation records no constants (format 1, before composing existed); "
                         "distil the run again")
    constants = {sp.Symbol(k, real=True): _table_value(v) for k, v in distilled["constants"].items()}
    template = distilled["template"]
    # an edge type's own constants first (its hop), then the distillation's
    edge_constants = [{sp.Symbol(k, real=True): _table_value(v) for k, v in place.items()}
                      for place in distilled.get("edge_constants", [{} for _ in distilled["edges"]])]
    size = len(distilled["edges"][0]["components"])

    def finish(expr):
        expr = expr.xreplace(constants)
        expr = expr.xreplace({s: sp.Symbol(_named(str(s)), real=True) for s in expr.free_symbols})
        if digits is not None:  # significant digits: a coefficient's size says nothing of its term's
            expr = expr.xreplace({n: sp.Float(float(f"{float(n):.{digits}g}")) for n in expr.atoms(sp.Float)})
        return expr

    edge_exprs = [[expressions.parse(c["expression"], names).xreplace(own) for c in edge["components"]]
                  for edge, names, own in zip(distilled["edges"], distilled["edge_names"], edge_constants)]
    out = {}
    for j, node in enumerate(distilled["nodes"]):
        names = distilled["node_names"][j]
        messages = {sp.Symbol(f"m{c + 1}", real=True): sp.Integer(0) for c in range(size)}
        for k, receiver in enumerate(template[1]):
            if receiver == j:
                for c in range(size):
                    messages[sp.Symbol(f"m{c + 1}", real=True)] += edge_exprs[k][c]
        channels = [finish(expressions.parse(o["expression"], names).xreplace(messages)) for o in node["outputs"]]
        channels = [_tidy(e) for e in channels]
        entry: dict[str, Any]
        if target == "sincos":
            s, c = channels
            angle = sp.atan2(s, c)
            entry = {"expression": sp.sstr(angle), "sin": sp.sstr(s), "cos": sp.sstr(c)}
        else:
            angle = channels[0]
            entry = {"expression": sp.sstr(angle)}
        entry.update(latex=sp.latex(angle), complexity=expressions.complexity(angle))
        out[f"theta_{j + 1}"] = entry
    return out


class ComposedConv(torch.nn.Module):
    """A layer that outputs the composed IK expressions (:func:`compose`) in the model's target, for ``test
    --distilled``: node j's output is ``(s_j, c_j)`` (``sincos``) or ``theta_j`` (``angle``), evaluated in float64
    by sympy's ``lambdify`` (torch tensors through numpy) from the graph's node features and link lengths.

    Args:
        ik: what :func:`compose` returns.
        node_names: the names of the node features (one joint's, :func:`~graphmatic_pl.symbolic.record.
            node_feature_names`, without the messages).
        length_column: the column of the edge features holding the receiver's link length ``U_r``.
        target: ``sincos`` or ``angle``.
        template: (2, E) the edges of the graphs it was distilled on.
    """

    def __init__(self, ik: Mapping[str, Mapping[str, str]], node_names: Sequence[str], length_column: int,
                 target: str, template: Tensor) -> None:
        super().__init__()
        sp = _sympy()
        self.template = template.cpu().clone()
        joints = int(self.template.max()) + 1
        self.node_names, self.length_column, self.target = list(node_names), length_column, target
        self.variables = [sp.Symbol(n, real=True) for n in self.node_names] + [
            sp.Symbol(length_name(k + 1), real=True) for k in range(joints)]
        keys = ("sin", "cos") if target == "sincos" else ("expression",)
        self._functions = [[sp.lambdify(self.variables, sp.sympify(ik[f"theta_{j + 1}"][key], locals={
            str(v): v for v in self.variables}), "numpy") for key in keys] for j in range(joints)]

    def forward_uniform(self, x: Tensor, edge_attr: Tensor, template: Tensor) -> Tensor:
        if not torch.equal(template.cpu(), self.template) or x.shape[-1] != len(self.node_names):
            raise UserInputError(f"--composed: graphs of {x.shape[1]} nodes of {x.shape[-1]} features and "
                                 f"{template.shape[1]} edges; the expressions are of graphs of "
                                 f"{len(self._functions)} nodes of {len(self.node_names)} features and "
                                 f"{self.template.shape[1]} edges (the data config it was distilled with)")
        dtype, size, n = x.dtype, x.shape[0], x.shape[1]
        lengths = torch.zeros(size, n, dtype=torch.float64)
        receiver = template[1].cpu()
        lengths[:, receiver] = edge_attr[..., self.length_column].double().cpu()
        out = torch.empty(size, n, len(self._functions[0]), dtype=torch.float64)
        for j, row in enumerate(self._functions):
            node = x[:, j, :].double().cpu().numpy()
            args = [node[:, k] for k in range(node.shape[1])] + [lengths[:, k].numpy() for k in range(n)]
            for c, function in enumerate(row):
                value = np.broadcast_to(np.asarray(function(*args), dtype=np.float64), (size,))
                out[:, j, c] = torch.from_numpy(value.copy())  # a constant broadcasts read-only
        return out.to(device=x.device, dtype=dtype)

    def forward(self, x: Tensor, edge_index: Tensor, edge_attr: Tensor) -> Tensor:
        raise ValueError("ComposedConv evaluates graphs of one topology: batches with an edge_template")
