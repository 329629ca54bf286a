"""Symbolic regression backends behind one call: a Pareto front of formulas for ``y ~ f(X)``.

* ``operon`` (:mod:`pyoperon`, Operon's C++ genetic programming with nonlinear least squares on the constants,
  NSGA-II on accuracy and length: its front is the library's own);
* ``gplearn`` (:mod:`gplearn`, pure Python; with a protected ``atan2`` primitive, which Operon lacks; its front
  is the best program of each length in the last generation).

Both are the optional extra ``symbolic`` (``pip install -e ".[symbolic]"``); :func:`require` says so in one
line when one is missing. Every formula comes back as text in the variables' names, parsed and scored by the
same evaluation (:func:`graphmatic_pl.symbolic.expressions.to_torch`) whatever the library, so the figures of
two libraries compare.
"""

from __future__ import annotations

import importlib.util
import math
import time
from dataclasses import dataclass

import numpy as np
import torch

from graphmatic_pl.errors import UserInputError
from graphmatic_pl.symbolic import expressions

__all__ = ["LIBRARIES", "EXACT_R2", "OPERON_SYMBOLS", "check_symbols", "Candidate", "require", "pareto_front",
           "select", "r2_score"]

#: library name -> the module it needs
LIBRARIES = {"operon": "pyoperon", "gplearn": "gplearn"}
#: Operon's primitives: no log, sqrt or exp, whose domains break an expression outside its fit range
OPERON_SYMBOLS = "add,sub,mul,div,square,sin,cos,atan,constant,variable"
#: Operon's primitives (pyoperon 0.6's ``allowed_symbols``, as its docstring lists them).
OPERON_KNOWN_SYMBOLS = ("add", "sub", "mul", "div", "fmin", "fmax", "aq", "pow", "powabs", "abs", "acos", "asin",
                        "atan", "cbrt", "ceil", "cos", "cosh", "exp", "floor", "log", "logabs", "log1p", "sin",
                        "sinh", "sqrt", "sqrtabs", "tan", "tanh", "square", "constant", "variable")
#: Fit R² above which a formula fits its target to round-off (a search with restarts stops at one).
EXACT_R2 = 1 - 1e-10
#: Levenberg-Marquardt iterations on every offspring's constants (pyoperon's ``optimizer_iterations``)
OPERON_OPTIMIZER_ITERATIONS = 10
#: A feature of :func:`library_path` whose spread is below this share of its scale is constant at the precision of
#: the recorded inputs (float32 models: 2^-23 = 1.2e-7, with a margin for the products of two features): for dof3,
#: cos(roll) is +-4.4e-8 at float32, and a fit that leans on it writes a coefficient of 4e7 on round-off.
CONSTANT_AT_PRECISION = 64 * float(np.finfo(np.float32).eps)
#: The largest weight a library formula may give a standardised feature, in units of the target's spread, and the
#: largest condition number of its standardised design: beyond either the fit is cancelling features, not using them.
MAX_COEFFICIENT = 1e3
MAX_CONDITION = 1e6


@dataclass
class Candidate:
    """One formula of a front: its text (variables by name), its tree's node count and its R² on the fit data."""

    text: str
    complexity: int
    r2: float
    mse: float


def require(library: str) -> None:
    """Refuse an unknown or missing library in one line (naming the extra that installs it)."""
    if library not in LIBRARIES:
        raise UserInputError(f"--library '{library}': expected one of {', '.join(LIBRARIES)}")
    if importlib.util.find_spec(LIBRARIES[library]) is None or importlib.util.find_spec("sympy") is None:
        raise UserInputError(f"--library {library}: {LIBRARIES[library]} (or sympy) is not installed; install the "
                             "extra: pip install -e \".[symbolic]\"")


def r2_score(y: np.ndarray, pred: np.ndarray) -> float:
    """R² of ``pred`` against ``y`` (1 - SSE / SST; ``-inf`` for a non-finite prediction; 1 or 0 for a constant
    ``y``, matched or not)."""
    if not np.all(np.isfinite(pred)):
        return -math.inf
    sse = float(np.sum((y - pred) ** 2))
    sst = float(np.sum((y - y.mean()) ** 2))
    if sst == 0.0:
        return 1.0 if sse <= 1e-24 * max(1, len(y)) else 0.0
    return 1.0 - sse / sst


def evaluate(text: str, names: list[str], X: np.ndarray) -> np.ndarray:
    """The formula ``text`` on the rows of ``X`` (columns ``names``), float64."""
    return _evaluate(expressions.parse(text, names), names, X)


def _evaluate(expr, names: list[str], X: np.ndarray) -> np.ndarray:
    return expressions.to_torch(expr, names)(torch.as_tensor(X, dtype=torch.float64)).numpy()


def _score(text: str, names: list[str], X: np.ndarray, y: np.ndarray) -> Candidate | None:
    try:
        expr = expressions.parse(text, names)
        pred = _evaluate(expr, names, X)
    except (ValueError, TypeError, RuntimeError):
        return None
    r2 = r2_score(y, pred)
    mse = float(np.mean((y - pred) ** 2)) if math.isfinite(r2) else math.inf
    return Candidate(str(expr), expressions.complexity(expr), r2, mse)


def _operon(X, y, names, time_limit, seed, max_length, symbols=OPERON_SYMBOLS):
    from pyoperon.sklearn import SymbolicRegressor

    # optimizer_iterations: pyoperon 0.6's default of 0 leaves every constant where the mutation put it (no
    # Levenberg-Marquardt at all); 10 is its README's example and what the exact recoveries of docs/symbolic.md took.
    regressor = SymbolicRegressor(allowed_symbols=symbols, objectives=["r2", "length"], max_length=max_length,
                                  population_size=1000, generations=1_000_000, max_evaluations=10 ** 9,
                                  optimizer_iterations=OPERON_OPTIMIZER_ITERATIONS,
                                  max_time=max(1, int(time_limit)), n_threads=1, random_state=seed)
    regressor.fit(X, y)
    return [regressor.get_model_string(p["tree"], 8, names=names) for p in regressor.pareto_front_]


def _gplearn_atan2():
    from gplearn.functions import make_function

    return make_function(function=lambda a, b: np.arctan2(a, b), name="atan2", arity=2)


#: gplearn's program text -> sympy: its protected operations read as the plain ones (the score is recomputed on
#: the plain ones, so where protection mattered it shows).
_GPLEARN_TEXT = {"add": "({} + {})", "sub": "({} - {})", "mul": "({} * {})", "div": "({} / {})", "sin": "sin({})",
                 "cos": "cos({})", "atan2": "atan2({}, {})", "neg": "(-{})", "sqrt": "sqrt(Abs({}))"}


def _gplearn_text(program, names) -> str:
    """Infix text of a gplearn program (its prefix list of functions, variable indices and constants)."""
    stack = []
    for node in reversed(program.program):
        if isinstance(node, (int, np.integer)):
            stack.append(names[int(node)])
        elif isinstance(node, (float, np.floating)):
            stack.append(repr(float(node)))
        else:
            args = [stack.pop() for _ in range(node.arity)]
            stack.append(_GPLEARN_TEXT[node.name].format(*args))
    return stack[0]


def _gplearn(X, y, names, time_limit, seed, max_length):
    from gplearn.genetic import SymbolicRegressor

    regressor = SymbolicRegressor(population_size=1000, generations=1, function_set=("add", "sub", "mul", "div",
                                  "sin", "cos", "neg", _gplearn_atan2()), parsimony_coefficient=0.001,
                                  const_range=(-2.0, 2.0), init_depth=(2, 5), random_state=seed, warm_start=True,
                                  n_jobs=1)
    start = time.monotonic()
    generations = 0
    while time.monotonic() - start < time_limit or generations == 0:
        generations += 1
        regressor.set_params(generations=generations)
        regressor.fit(X, y)
    best: dict[int, object] = {}
    for program in regressor._programs[-1]:
        if program is None or program.length_ > max_length:
            continue
        held = best.get(program.length_)
        if held is None or program.raw_fitness_ < held.raw_fitness_:
            best[program.length_] = program
    best.setdefault(regressor._program.length_, regressor._program)
    return [_gplearn_text(program, names) for program in best.values()]


def linear_path(X: np.ndarray, y: np.ndarray, names: list[str], steps: int | None = None) -> list[str]:
    """Least-squares linear formulas of 1, 2, ... variables, each adding the variable that lowers the error most
    (forward stepwise selection), as text.

    They join every front: genetic programming finds a sum of many weighted inputs slowly (Operon in 10 s reaches
    R² 0.67 where the least-squares line of the same 13 inputs reaches 0.92, on RG-F-3's phi_v; ``docs/symbolic.md``),
    and a linear formula is as explainable as any.
    """
    rows, k = X.shape
    steps = min(k, steps or k)
    chosen: list[int] = []
    texts = []
    for _ in range(steps):
        best = None
        for j in range(k):
            if j in chosen:
                continue
            A = np.c_[X[:, chosen + [j]], np.ones(rows)]
            coef, *_ = np.linalg.lstsq(A, y, rcond=None)
            sse = float(np.sum((A @ coef - y) ** 2))
            if best is None or sse < best[0]:
                best = (sse, j, coef)
        _, j, coef = best
        chosen.append(j)
        terms = [f"({float(c)!r})*{names[v]}" for c, v in zip(coef[:-1], chosen)]
        texts.append(" + ".join([*terms, f"({float(coef[-1])!r})"]))
    return texts


#: Inputs that are angles (radians): their sine and cosine join :func:`library_path`'s features.
ANGLE_PREFIXES = ("roll", "pitch", "yaw", "theta_ref")


def _features(X: np.ndarray, names: list[str]) -> tuple[np.ndarray, list[str], np.ndarray]:
    """The sparse-regression library of inputs ``X``: every input, the sine and cosine of every angle input, and every
    product of two of these (squares included), with each feature's scale (an input's largest magnitude, 1 for a
    sine or cosine, the product of the factors' scales for a product), against which its spread is judged."""
    columns, labels = [X[:, k] for k in range(X.shape[1])], list(names)
    scales = [max(1.0, float(np.abs(X[:, k]).max(initial=0.0))) for k in range(X.shape[1])]
    for k, name in enumerate(names):
        if name.startswith(ANGLE_PREFIXES):
            columns += [np.sin(X[:, k]), np.cos(X[:, k])]
            labels += [f"sin({name})", f"cos({name})"]
            scales += [1.0, 1.0]
    base = len(columns)
    for a in range(base):
        for b in range(a, base):
            columns.append(columns[a] * columns[b])
            labels.append(f"{labels[a]}*{labels[b]}")
            scales.append(scales[a] * scales[b])
    return np.stack(columns, axis=1), labels, np.array(scales)


def library_path(X: np.ndarray, y: np.ndarray, names: list[str], steps: int = 20) -> list[str]:
    """Sparse least-squares formulas over a library of features (:func:`_features`: inputs, sines and cosines of the
    angles, products of two), of 1 .. ``steps`` terms, each step adding the feature most correlated with the residual
    and refitting all coefficients (orthogonal matching pursuit; SINDy's idea, Brunton et al. 2016), as text.

    Numerics: a feature constant at the inputs' precision (:data:`CONSTANT_AT_PRECISION` of its scale) never enters;
    a feature whose addition makes the standardised design worse conditioned than :data:`MAX_CONDITION` or gives a
    weight above :data:`MAX_COEFFICIENT` target spreads is refused and the next one tried.

    On RG-N-3 with feedback, phi_v's correction of joint 2 is R² 0.9997 with 5 such terms, where Operon in 10 s
    reaches 0.29 (``docs/symbolic.md``).
    """
    F, labels, scales = _features(X, names)
    spread = F.std(0)
    usable = spread > CONSTANT_AT_PRECISION * scales
    centred = (F - F.mean(0)) / np.where(usable, spread, 1.0)
    y_spread = max(float(y.std()), 1e-300)
    chosen: list[int] = []
    texts = []
    residual = y - y.mean()
    while len(chosen) < steps and usable.sum() > len(chosen):
        score = np.abs(centred.T @ residual)
        score[~usable] = -1.0
        score[chosen] = -1.0
        candidate = int(np.argmax(score))
        if score[candidate] < 0:
            break
        design = np.c_[centred[:, chosen + [candidate]], np.ones(len(y))]
        coef, *_ = np.linalg.lstsq(design, y, rcond=None)
        if np.linalg.cond(design) > MAX_CONDITION or np.abs(coef[:-1]).max() > MAX_COEFFICIENT * y_spread:
            usable[candidate] = False
            continue
        chosen.append(candidate)
        A = np.c_[F[:, chosen], np.ones(len(y))]
        coef, *_ = np.linalg.lstsq(A, y, rcond=None)
        residual = y - A @ coef
        terms = [f"({float(c)!r})*{labels[j]}" for c, j in zip(coef[:-1], chosen)]
        texts.append(" + ".join([*terms, f"({float(coef[-1])!r})"]))
    return texts


def check_symbols(symbols: str | None, option: str = "--symbols") -> None:
    """Refuse with one line a primitive Operon does not know or a set without variables."""
    if symbols is None:
        return
    given = [s.strip() for s in symbols.split(",")]
    unknown = [s for s in given if s not in OPERON_KNOWN_SYMBOLS]
    if unknown or "variable" not in given:
        raise UserInputError(f"{option} {symbols}: " + (f"unknown {', '.join(unknown)}; " if unknown else "")
                             + f"expected a comma-separated list of {', '.join(OPERON_KNOWN_SYMBOLS)}, "
                             "with variable")


def pareto_front(X: np.ndarray, y: np.ndarray, names: list[str], *, library: str = "operon",
                 time_limit: float = 10.0, seed: int = 0, max_length: int = 40,
                 symbols: str | None = None, shortcut: bool = True) -> list[Candidate]:
    """The non-dominated formulas (complexity against error on ``X, y``) of one search, with the least-squares linear
    formulas of :func:`linear_path`, the sparse library formulas of :func:`library_path` and the mean, simplest
    first.

    Args:
        X: (rows, k) inputs, columns ``names`` (names a sympy symbol can carry).
        y: (rows,) the values to fit.
        library: a key of :data:`LIBRARIES`.
        time_limit: seconds of search.
        seed: the search's seed.
        max_length: the largest tree the search may build.
        symbols: Operon's primitives (``allowed_symbols``; default :data:`OPERON_SYMBOLS`); gplearn keeps its own.

    With ``shortcut``, where a least-squares linear formula already fits to round-off (:data:`EXACT_R2`; a message
    linear in the lengths, ``model.message_lengths: linear``) on ten times more rows than it has terms, no search is
    run: nothing shorter can fit better.
    """
    require(library)
    X, y = np.ascontiguousarray(X, dtype=np.float64), np.ascontiguousarray(y, dtype=np.float64)
    def scores(texts: list[str]) -> list[Candidate | None]:
        return [_score(t, list(names), X, y) for t in texts]

    if X.shape[1] == 0 or np.ptp(y) == 0.0:
        candidates = scores([repr(float(y.mean()))])
    else:
        linear = scores(linear_path(X, y, list(names)))  # scored once: for the shortcut and for the front
        enough_rows = X.shape[0] >= 10 * (X.shape[1] + 1)
        if shortcut and enough_rows and any(c is not None and c.r2 >= EXACT_R2 for c in linear):
            found = []
        elif library == "operon":
            found = _operon(X, y, list(names), time_limit, seed, max_length, symbols or OPERON_SYMBOLS)
        else:
            found = _gplearn(X, y, list(names), time_limit, seed, max_length)
        candidates = [*scores(found), *linear, *scores([*library_path(X, y, list(names)), repr(float(y.mean()))])]
    scored = [c for c in candidates if c is not None and math.isfinite(c.r2)]
    scored.sort(key=lambda c: (c.complexity, c.mse))
    front, best = [], math.inf
    for candidate in scored:
        if candidate.mse < best:
            front.append(candidate)
            best = candidate.mse
    return front


def select(front: list[Candidate], *, r2_floor: float = 0.99, rule: str = "knee") -> Candidate:
    """The formula kept from a front (simplest first).

    ``knee``: Cranmer et al.'s criterion, the largest drop of log error per unit of complexity from the previous
    formula of the front, among the formulas whose fit R² reaches ``r2_floor`` (and the simplest of those if it is
    the first); the most accurate formula when none reaches it. ``front``: the same criterion over the whole front,
    with no R² floor (Cranmer et al.'s own rule; the constant first formula never wins it). ``accurate``: the most
    accurate formula.
    """
    if not front:
        raise ValueError("select: an empty front")
    accurate = min(front, key=lambda c: c.mse)
    if rule == "accurate":
        return accurate
    if rule == "front":
        if len(front) == 1:
            return front[0]
        return front[max(range(1, len(front)), key=lambda k: (_drop(front, k), -k))]
    if rule != "knee":
        raise UserInputError(f"selection rule '{rule}': expected knee, front or accurate")
    eligible = [k for k, c in enumerate(front) if c.r2 >= r2_floor]
    if not eligible:
        return accurate
    # The drop of each eligible formula is measured from the formula before it on the front, eligible or not.
    return front[max(eligible, key=lambda k: (_drop(front, k), -k))]


def _drop(front: list[Candidate], k: int) -> float:
    """Cranmer et al.'s score of formula ``k`` of a front: -d log(MSE) / d complexity from formula ``k - 1``."""
    if k == 0:
        return math.inf
    tiny = 1e-300
    return -(math.log(front[k].mse + tiny) - math.log(front[k - 1].mse + tiny)) / max(
        1, front[k].complexity - front[k - 1].complexity)
