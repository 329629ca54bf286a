"""Distil a trained GraphMatic layer into expressions: record phi_e and phi_v, fit them per edge and node type,
keep one formula each, and write ``distilled.json`` and ``distilled.md`` into the fit's ``distilled/`` (never
among the fit's own files: :mod:`graphmatic_pl.run_folder`).

Following Cranmer et al. 2020 ("Discovering Symbolic Models from Deep Learning with Inductive Biases"): the
message components of largest variance are fitted (the others are held at their mean), phi_v is fitted on the
MLP's own aggregated messages, and each formula is picked from its Pareto front by the largest drop of log error
per unit of complexity, here among the formulas whose R² against the MLP reaches a floor
(:func:`graphmatic_pl.symbolic.regress.select`).

The formulas are fitted on the early-stop split (held-out samples of the training configurations) and scored on
the validation split (other configurations within the family's ranges) and the extrapolation configuration.
"""

from __future__ import annotations

import inspect
import json
import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from graphmatic_pl.errors import UserInputError
from graphmatic_pl.symbolic import expressions
from graphmatic_pl.symbolic.conv import SymbolicConv
from graphmatic_pl.symbolic.exact import composable
from graphmatic_pl.symbolic.record import Records, edge_feature_names, record, varying_columns
from graphmatic_pl.symbolic.regress import (
    CONSTANT_AT_PRECISION,
    EXACT_R2,
    OPERON_OPTIMIZER_ITERATIONS,
    check_symbols,
    evaluate,
    pareto_front,
    r2_score,
    require,
    select,
)

__all__ = ["distill", "load_run", "load_distilled", "distilled_layer", "composed_layer", "symbolic_conv", "write",
           "output_folder", "DISTILLED", "FORMAT"]

#: File names written into the fit's distilled/ (:func:`output_folder`).
DISTILLED = "distilled.json"
REPORT = "distilled.md"
#: The formulas found so far by an unfinished distillation (removed once distilled.json is written).
PROGRESS = ".distill-progress.json"
FORMAT = 2
#: Formats :func:`load_distilled` reads (2 added ``constants`` and ``ik``; a format-1 file loads without them).
READABLE_FORMATS = (1, 2)
#: What joins the library's front (recorded, so that a distillation made before is redone, not reused).
CANDIDATES = "library + linear path + sparse feature library (20 terms) + mean"
#: Share of the message variance the components of ``components="auto"`` hold together.
SIGNIFICANT_SHARE = 0.99
#: What phi_v's formulas may be fitted to (``--node-target``): the MLP's outputs, or the true angles.
NODE_TARGETS = ("teacher", "truth")
#: A fit is to round-off where its R² reaches :data:`EXACT_R2` or its error is within this share of the target's
#: largest value, 8 float32 ulps: the records are float32 (a message that varies little over the arms cannot reach
#: the R² of a float64 fit however exact its formula).
ROUND_OFF = 8 * float(np.finfo(np.float32).eps)
#: The largest tree a search may build (``--max-length``).
MAX_LENGTH = 40
#: Relative spread below which a recorded input is constant (the models run in float32; 64 ulp of margin).
PRECISION = CONSTANT_AT_PRECISION
#: Splits the formulas are scored on, beside the one they are fitted on.
HELD_OUT = ("validation", "extrapolation")


def output_folder(run: str | os.PathLike) -> Path:
    """Where the distillation of the fit in ``run`` goes: ``<run>/distilled/``."""
    from graphmatic_pl.run_folder import DISTILLATION

    return Path(run) / DISTILLATION


def load_run(folder: str | os.PathLike):
    """The trained model, its data module (any split) and its checkpoint, from a fit's folder.

    Raises:
        UserInputError: the folder does not exist or holds no checkpoint.
    """
    from graphmatic_pl.ik.solver import LearnedIK
    from graphmatic_pl.run_folder import best_checkpoint

    folder = Path(folder)
    if not folder.is_dir():
        raise UserInputError(f"run folder '{folder}' does not exist")
    if not any((folder / "checkpoints").glob("*.ckpt")):
        raise UserInputError(f"run folder '{folder}' holds no checkpoint (expected {folder}/checkpoints/*.ckpt, "
                             "written by fit)")
    ckpt = best_checkpoint(folder)
    model = LearnedIK.from_checkpoint(ckpt)
    if model.family.prismatic is not None:
        raise UserInputError(f"run folder '{folder}': its family '{model.family.name}' has a prismatic joint; the "
                             "distillation's inputs and its exact laws are of revolute joints (expected a family "
                             "without one)")
    return model, dict(model.data), ckpt


def _batch(data: dict, split: str, samples: int, seed: int):
    """A batch of at most ``samples`` graphs drawn at random from ``split`` (the data generated if missing)."""
    from graphmatic_pl.data.datamodule import GraphMaticDataModule

    known = inspect.signature(GraphMaticDataModule).parameters  # a checkpoint also records LightningCLI's keys
    args = {k: v for k, v in data.items() if k in known}
    module = GraphMaticDataModule(**{**args, "test_split": split if split != "early_stop" else "extrapolation"})
    module.prepare_data()
    module.setup("test")
    indices = module.split_indices(split)
    generator = torch.Generator().manual_seed(seed)
    pick = indices[torch.randperm(len(indices), generator=generator)[:samples]].sort().values
    return module.graphs(split).batch(pick)


def _rows(values: torch.Tensor, limit: int, seed: int) -> np.ndarray:
    """At most ``limit`` rows of ``values`` (rows, ...), drawn at random, as float64 numpy."""
    if values.shape[0] > limit:
        generator = torch.Generator().manual_seed(seed)
        values = values[torch.randperm(values.shape[0], generator=generator)[:limit]]
    return values.numpy()


def _fit(X: torch.Tensor, y: torch.Tensor, names: list[str], keep: list[int], held: dict[str, tuple], *,
         library: str, time_limit: float, seed: int, rows: int, rule: str, r2_floor: float,
         symbols: str | None = None, max_length: int = MAX_LENGTH, restarts: int = 1,
         offset: int | None = None) -> dict[str, Any]:
    """One formula for ``y ~ f(X[:, keep])``, with its front and its R² on the held-out splits.

    With ``offset`` (a column of ``X``), the formula fitted and scored is the correction ``y - X[:, offset]``, and
    the expression kept is that column's name plus it: RG's phi_v outputs theta_ref plus a small correction, and
    theta_ref alone already has R² 0.997 against it, so only the correction's R² says what was distilled.

    A formula of the front that fits to round-off (:data:`EXACT_R2`, :data:`ROUND_OFF`) on the fit rows and on the
    validation split (other arms than the fit rows', where a formula that interpolates the training arms fails) is
    kept, the simplest such; else the one ``rule`` picks. With ``restarts`` > 1 the search runs again with the next
    seed, up to ``restarts`` times, until its front holds one; the front of the most accurate formula is kept.
    """
    shift = X[:, offset] if offset is not None else torch.zeros_like(y)
    table = _rows(torch.cat([X[:, keep], (y - shift)[:, None]], dim=1), rows, seed)
    used = [names[k] for k in keep]

    def held_rows(text: str, split: str) -> tuple[np.ndarray, np.ndarray]:  # (values, the formula's) on a split
        hx, hy = held[split]
        hshift = hx[:, offset] if offset is not None else torch.zeros_like(hy)
        return (hy - hshift).numpy(), evaluate(text, used, hx[:, keep].numpy())

    def round_off(values: np.ndarray, predicted: np.ndarray) -> bool:  # a fit to round-off, float64 or float32
        error = np.abs(predicted - values)
        if not np.isfinite(error).all():
            return False
        return bool((r2_score(values, predicted) >= EXACT_R2 and np.var(values) > 0)
                    or float(error.max()) <= ROUND_OFF * float(np.abs(values).max()))

    judged_on = ["fit"] + (["validation"] if "validation" in held else [])

    def exact(candidate) -> bool:
        if not round_off(table[:, -1], evaluate(candidate.text, used, table[:, :-1])):
            return False
        return "validation" not in held or round_off(*held_rows(candidate.text, "validation"))

    front, chosen, searches = None, None, 0
    for restart in range(restarts):
        searches += 1
        # a least-squares line that fits the fit rows to round-off ends the first search; where it fails the
        # validation rows (too few rows: it interpolates them), the restarts search
        found = pareto_front(table[:, :-1], table[:, -1], used, library=library, time_limit=time_limit,
                             seed=seed + restart, max_length=max_length, symbols=symbols, shortcut=restart == 0)
        exact_fits = [c for c in found if exact(c)]
        if exact_fits:
            front, chosen = found, exact_fits[0]
            break
        if front is None or found[-1].mse < front[-1].mse:  # a front's last formula is its most accurate
            front = found
    # every formula of every front was judged: one the rule picks is not exact
    exact_fit = chosen is not None
    if chosen is None:
        chosen = select(front, rule=rule, r2_floor=r2_floor)
    text = chosen.text if offset is None else f"{names[offset]} + ({chosen.text})"
    expr = expressions.parse(text, names)
    entry = {"expression": text, "latex": expressions.latex(expr), "complexity": chosen.complexity,
             "inputs": used, "r2_fit": chosen.r2, "searches": searches, "exact_fit": exact_fit,
             "exact_judged_on": judged_on,
             "front": [{"expression": c.text, "complexity": c.complexity, "r2_fit": c.r2} for c in front]}
    if offset is not None:
        entry["fitted"] = f"{text} - {names[offset]}: the correction"
    for split in held:
        entry[f"r2_{split}"] = r2_score(*held_rows(chosen.text, split))
    return entry


def distill(folder: str | os.PathLike, *, library: str = "operon", components: int | str | None = None,
            time_limit: float = 10.0, samples: int = 2000, rows: int = 4000, seed: int = 0, rule: str = "knee",
            r2_floor: float = 0.99, shared_edges: bool = False, compose: bool = False,
            node_target: str = "teacher", symbols: str | None = None, max_length: int = MAX_LENGTH,
            restarts: int = 1, progress: bool = True) -> dict[str, Any]:
    """Distil the layer of the fit in ``folder``; returns what :func:`write` writes.

    Args:
        folder: a fit's run folder (``checkpoints/`` and ``config.yaml``).
        library: ``operon`` or ``gplearn`` (:data:`graphmatic_pl.symbolic.regress.LIBRARIES`).
        components: how many message components to fit, those of largest variance (default: all); ``"auto"``:
            the fewest whose variance shares sum to :data:`SIGNIFICANT_SHARE` (Cranmer et al.'s significant ones).
        time_limit: seconds of search per formula.
        samples: graphs recorded per split.
        rows: rows a search fits on (drawn from the recorded ones).
        seed: seed of the draws and the searches.
        rule, r2_floor: how a formula is picked from its front (:func:`graphmatic_pl.symbolic.regress.select`).
        shared_edges: fit one phi_e formula per component for every edge (the layer's own sharing, Cranmer et al.'s
            setting), in the sender's and receiver's features named ``_s`` and ``_r`` (``alpha_s``, ``U_r``,
            ``theta_off_s``), instead of one per edge type.
        compose: refuse, before any search, a layer that has no IK expressions to compose (:func:`composable`).
        node_target: what phi_v's formulas are fitted to: ``"teacher"``, the MLP's outputs (Cranmer et al.'s, the
            distillation of the layer); ``"truth"`` (ours), the graphs' true joint angles in the model's target, in
            the MLP's own message coordinates: the law phi_v approximates, found in the inputs the graph model gives
            it (``docs/symbolic.md``). phi_e is fitted to the MLP's messages either way.
        symbols: Operon's primitives (default: :data:`graphmatic_pl.symbolic.regress.OPERON_SYMBOLS`).
        max_length: the largest tree a search may build.
        restarts: searches per formula, each with the next seed, until one fits to round-off
            (:func:`_fit`).
        progress: show a progress bar.
    """
    folder = Path(folder)
    model, data, ckpt = load_run(folder)
    require(library)
    if compose and (why := composable(model.settings, model.module.hparams.target)) is not None:
        raise UserInputError(f"distill --compose {folder}: {why}")
    module, settings = model.module, model.settings
    check_symbols(symbols)
    if restarts < 1 or max_length < 2:
        raise UserInputError(f"--restarts {restarts}, --max-length {max_length}: expected >= 1 and >= 2")
    if node_target not in NODE_TARGETS:
        raise UserInputError(f"--node-target {node_target}: expected one of {', '.join(NODE_TARGETS)}")
    size = module.hparams.message_size
    if components is not None and components != "auto" and not 1 <= int(components) <= size:
        raise UserInputError(f"--components {components}: expected 1 to {size} (the message size) or auto")
    start = time.monotonic()
    fit = record(module, _batch(data, "early_stop", samples, seed), settings)
    held = {split: record(module, _batch(data, split, samples, seed), settings) for split in HELD_OUT
            if split != "validation" or data.get("validation_samples", 1)}
    variance = fit.messages.reshape(-1, size).var(0)
    order = torch.argsort(variance, descending=True).tolist()
    share = (variance / variance.sum().clamp_min(1e-300)).tolist()
    if components == "auto":
        cumulative = np.cumsum([share[c] for c in order])
        count = min(size, int(np.searchsorted(cumulative, SIGNIFICANT_SHARE) + 1))
    else:
        count = size if components is None else int(components)
    chosen = sorted(order[:count])
    options = {"library": library, "time_limit": time_limit, "seed": seed, "rows": rows, "rule": rule,
               "r2_floor": r2_floor, "candidates": CANDIDATES, "shared_edges": shared_edges,
               "node_target": node_target, "symbols": symbols, "max_length": max_length, "restarts": restarts,
               "operon_optimizer_iterations": OPERON_OPTIMIZER_ITERATIONS}
    # what a search is run with; the rest of the options are recorded beside its formulas
    search = {k: options[k] for k in ("library", "time_limit", "seed", "rows", "rule", "r2_floor", "symbols",
                                      "max_length", "restarts")}
    edges_n, nodes_n = fit.template.shape[1], fit.node_inputs.shape[1]
    jobs = (1 if shared_edges else edges_n) * count + nodes_n * fit.outputs.shape[-1]
    from tqdm.auto import tqdm

    # A formula takes seconds to minutes and a distillation hundreds of them: each is kept as it is found, so that a
    # rerun with the same options resumes where an interrupted one stopped.
    key = {**options, "components": count, "samples": samples, "checkpoint": ckpt.name, "format": FORMAT}
    out = output_folder(folder)
    partial = out / PROGRESS
    done = {}
    if partial.is_file():
        try:
            held_progress = json.loads(partial.read_text())
            done = held_progress["formulas"] if held_progress.get("key") == key else {}
        except (json.JSONDecodeError, KeyError, TypeError):
            done = {}

    def fitted(name: str, *args, **kwargs) -> dict:
        if name not in done:
            done[name] = _fit(*args, **kwargs, **search)
            out.mkdir(exist_ok=True)
            tmp = out / f".{PROGRESS}.tmp"
            tmp.write_text(json.dumps({"key": key, "formulas": done}))
            tmp.replace(partial)
        bar.update()
        return done[name]

    bar = tqdm(total=jobs, desc="distill", unit="formula", disable=not progress)
    edges = []
    shared: dict[int, dict] = {}
    if shared_edges:
        generic = [_generic_edge_names(names, s, r, fit.node_inputs.shape[-1] - size)
                   for names, (s, r) in zip(fit.edge_names, fit.template.t().tolist())]
        if any(g != generic[0] for g in generic):
            raise UserInputError("--shared-edges: the edges carry different inputs (a family with mixed rows)")
        stacked = fit.edge_inputs.reshape(-1, fit.edge_inputs.shape[-1])
        keep = varying_columns(stacked, generic[0], PRECISION)
        for c in chosen:
            held_c = {split: (h.edge_inputs.reshape(-1, stacked.shape[-1]), h.messages[..., c].reshape(-1))
                      for split, h in held.items()}
            shared[c] = fitted(f"shared-m{c}", stacked, fit.messages[..., c].reshape(-1), generic[0], keep, held_c)
    for k, (s, r) in enumerate(fit.template.t().tolist()):
        names = fit.edge_names[k]
        keep = varying_columns(fit.edge_inputs[:, k], names, PRECISION)
        entry = {"sender": s + 1, "receiver": r + 1, "components": []}
        for c in range(size):
            if c in chosen and shared_edges:
                formula = {**shared[c], "expression": _specific(shared[c]["expression"], generic[k], names),
                           "shared": shared[c]["expression"]}
            elif c in chosen:
                held_k = {split: (h.edge_inputs[:, k], h.messages[:, k, c]) for split, h in held.items()}
                formula = fitted(f"edge{k}-m{c}", fit.edge_inputs[:, k], fit.messages[:, k, c], names, keep, held_k)
            else:
                formula = {"expression": repr(float(fit.messages[:, k, c].mean())), "held_constant": True}
            entry["components"].append({"component": c + 1, **formula})
        edges.append(entry)
    reference = settings["mode"] == "rg" and module.hparams.target == "angle"

    def offset(j: int) -> int | None:  # RG's angle: phi_v refines theta_ref, the last node feature
        return fit.node_names[j].index(f"theta_ref{j + 1}") if reference else None

    def node_values(records: Records) -> Tensor:  # what phi_v's formulas fit
        return records.truths if node_target == "truth" else records.outputs

    nodes = []
    message_columns = {len(fit.node_names[0]) - size + c: c for c in range(size)}
    for j in range(nodes_n):
        names = fit.node_names[j]
        keep = [i for i in varying_columns(fit.node_inputs[:, j], names, PRECISION)
                if i not in message_columns or message_columns[i] in chosen]
        entry = {"joint": j + 1, "outputs": []}
        for o in range(fit.outputs.shape[-1]):
            held_j = {split: (h.node_inputs[:, j], node_values(h)[:, j, o]) for split, h in held.items()}
            formula = fitted(f"node{j}-out{o}", fit.node_inputs[:, j], node_values(fit)[:, j, o], names, keep, held_j,
                             offset=offset(j))
            entry["outputs"].append({"channel": o + 1, **formula})
        nodes.append(entry)
    bar.close()
    result = {
        "format": FORMAT,
        "checkpoint": os.path.relpath(ckpt, out),  # relative to distilled.json
        "settings": settings,
        "target": module.hparams.target,
        "options": {**options, "components": count, "samples": samples},
        "seconds": time.monotonic() - start,
        "message_variance_share": share,
        "fitted_components": [c + 1 for c in chosen],
        "template": fit.template.tolist(),
        "edge_names": fit.edge_names,
        "node_names": fit.node_names,
        "edges": edges,
        "nodes": nodes,
    }
    if module.conv.message_log_var is not None:  # the KL bottleneck (model.message_kl): each component's KL
        with torch.no_grad():
            result["message_kl"] = module.conv.kl_per_component(fit.messages).tolist()
    result["constants"], result["edge_constants"] = _constants(fit)
    conv = symbolic_conv(result)
    result["layer_r2"] = {split: _layer_r2(conv, h, reference) for split, h in held.items()}
    if composable(settings, result["target"]) is None:
        from graphmatic_pl.symbolic.exact import compose

        try:
            result["ik"] = compose(result)
        except ValueError as err:  # the formulas are kept; what failed is said where the expressions would be
            result["ik_error"] = str(err)
    return result


def _generic_edge_names(names: list[str], sender: int, receiver: int, features: int) -> list[str]:
    """An edge type's input names (:class:`Records`) with the joint numbers of its ends replaced by ``_s`` (sender)
    and ``_r`` (receiver): ``theta_off2 -> theta_off_s``, ``U3 -> U_r``; the pose keeps its names."""
    ends = {f"alpha{sender + 1}": "alpha_s", f"U{sender + 1}": "U_s", f"alpha{receiver + 1}": "alpha_r",
            f"U{receiver + 1}": "U_r"}
    out = []
    for i, name in enumerate(names):
        end = "s" if i < features else "r" if i < 2 * features else None
        prefix = name.rstrip("0123456789")
        if end is not None and prefix in ("theta_off", "theta_ref") and prefix != name:
            out.append(f"{prefix}_{end}")
        else:
            out.append(ends.get(name, name) if end is None else name)
    return out


def _specific(text: str, generic: list[str], names: list[str]) -> str:
    """A shared formula ``text`` (in ``generic`` names) written in one edge type's own ``names``."""
    import sympy

    expr = expressions.parse(text, generic)
    mapping = {}
    for g, n in zip(generic, names):
        mapping.setdefault(sympy.Symbol(g, real=True), sympy.Symbol(n, real=True))
    return sympy.sstr(expr.xreplace(mapping))


def _constant_columns(values: Tensor, names: list[str]) -> dict[str, float]:
    """The columns of ``values`` (rows, columns) constant at :data:`PRECISION`, by name, with their value."""
    out = {}
    for c, name in enumerate(names):
        column = values[:, c]
        if name not in out and float(column.max() - column.min()) <= PRECISION * max(1.0, float(column.abs().max())):
            out[name] = float(column.mean())
    return out


def _constants(records: Records) -> tuple[dict[str, float], list[dict[str, float]]]:
    """The inputs constant on every recorded row (at :data:`PRECISION`), with their value: what composing the
    formulas into one expression per joint substitutes (``theta_off2``, ``alpha1``, the dof3 arm's ``r33``).

    Returns:
        ``(constants, edge_constants)``: the names with one value wherever they are constant (the messages ``m1 ..``
        excepted), and per edge type its own constant inputs (an edge's ``hop`` is +1 on one edge and -1 on the
        reverse one: a value of the edge type, not of the name).
    """
    seen: dict[str, list[float]] = {}
    places = [_constant_columns(records.node_inputs[:, j], names) for j, names in enumerate(records.node_names)]
    edges = [_constant_columns(records.edge_inputs[:, k], names) for k, names in enumerate(records.edge_names)]
    for place in (*places, *edges):
        for name, value in place.items():
            if not (name.startswith("m") and name[1:].isdigit()):
                seen.setdefault(name, []).append(value)
    constants = {name: values[0] for name, values in seen.items()
                 if max(values) - min(values) <= PRECISION * max(1.0, max(abs(v) for v in values))}
    return constants, edges


def _layer_r2(conv: SymbolicConv, records: Records, reference: bool) -> float:
    """R² of the distilled layer's output against the MLP layer's on recorded graphs (every channel pooled; of the
    correction to theta_ref where phi_v refines it)."""
    size = records.node_inputs.shape[-1] - records.messages.shape[-1]
    x = records.node_inputs[..., :size]
    edge_attr = records.edge_inputs[..., 2 * size:]
    out = conv.forward_uniform(x, edge_attr, records.template)
    target = records.outputs
    if reference:
        out, target = out - x[..., -1:], target - x[..., -1:]
    return r2_score(target.reshape(-1).numpy(), out.reshape(-1).numpy())


def symbolic_conv(distilled: dict[str, Any]) -> SymbolicConv:
    """The :class:`SymbolicConv` of a distillation (what :func:`distill` returns, or :func:`load_distilled` reads)."""
    messages = [[c["expression"] for c in edge["components"]] for edge in distilled["edges"]]
    outputs = [[o["expression"] for o in node["outputs"]] for node in distilled["nodes"]]
    return SymbolicConv(torch.tensor(distilled["template"]), distilled["edge_names"], distilled["node_names"],
                        messages, outputs)


def load_distilled(path: str | os.PathLike) -> tuple[dict[str, Any], Path]:
    """A ``distilled.json`` and the checkpoint it was distilled from (the formulas are parsed by
    :func:`distilled_layer`).

    Raises:
        UserInputError: the file is missing, not JSON, not a distillation, or its checkpoint is gone.
    """
    path = Path(path)
    if not path.is_file():
        raise UserInputError(f"--distilled '{path}' does not exist")
    try:
        distilled = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise UserInputError(f"--distilled '{path}' is not JSON") from None
    keys = {"format", "checkpoint", "template", "edges", "nodes", "edge_names", "node_names"}
    if not isinstance(distilled, dict) or not keys <= set(distilled) or distilled["format"] not in READABLE_FORMATS:
        raise UserInputError(f"--distilled '{path}' is not a distillation written by distill (formats "
                             f"{', '.join(map(str, READABLE_FORMATS))})")
    ckpt = Path(os.path.normpath(path.parent / distilled["checkpoint"]))
    if not ckpt.is_file():
        raise UserInputError(f"--distilled '{path}': its checkpoint {ckpt} does not exist")
    return distilled, ckpt


def distilled_layer(path: str | os.PathLike) -> SymbolicConv:
    """The :class:`SymbolicConv` of a ``distilled.json`` (its formulas parsed once, here).

    Raises:
        UserInputError: as :func:`load_distilled`, or a formula that does not parse or names an unknown input.
    """
    distilled, _ = load_distilled(path)
    try:
        return symbolic_conv(distilled)
    except ValueError as err:
        raise UserInputError(f"--distilled '{path}': {err}") from None


def composed_layer(path: str | os.PathLike):
    """The :class:`~graphmatic_pl.symbolic.exact.ComposedConv` of a ``distilled.json``'s composed IK expressions.

    Raises:
        UserInputError: as :func:`load_distilled`, or a distillation without them (an RG layer, a format-1 file).
    """
    from graphmatic_pl.symbolic.exact import ComposedConv

    distilled, _ = load_distilled(path)
    if "ik" not in distilled:
        raise UserInputError(f"--composed: '{path}' holds no composed expressions (a DE layer distilled by this "
                             "version; run distill --compose)")
    settings = distilled["settings"]
    names = distilled["node_names"][0][:len(distilled["node_names"][0]) - len(distilled["edges"][0]["components"])]
    edge_names = edge_feature_names(0, 1, settings["edge_features"])
    if "U2" not in edge_names:
        raise UserInputError(f"--composed: edges of '{settings['edge_features']}' carry no receiver length")
    try:
        return ComposedConv(distilled["ik"], names, edge_names.index("U2"), distilled["target"],
                            torch.tensor(distilled["template"]))
    except (ValueError, TypeError, KeyError, SyntaxError) as err:  # sympify's errors are ValueError subclasses
        raise UserInputError(f"--composed: '{path}': its \"ik\" expressions do not parse ({err})") from None


def _fmt(value: float | None) -> str:
    return "–" if value is None or not math.isfinite(value) else f"{value:.4f}"


def report(distilled: dict[str, Any]) -> str:
    """``distilled.md``: every formula with its complexity and R² against the MLP."""
    options = distilled["options"]
    held = [s for s in HELD_OUT if f"r2_{s}" in next(iter(distilled["nodes"]))["outputs"][0]]
    lines = [
        "# Distilled GraphMatic layer",
        "",
        f"Library {options['library']}, {options['time_limit']} s per formula, {options['rows']} rows, "
        f"seed {options['seed']}, selection {options['rule']} (R² floor {options['r2_floor']}); message components "
        f"fitted: {', '.join(map(str, distilled['fitted_components']))} (variance shares "
        + ", ".join(f"{s:.3f}" for s in distilled["message_variance_share"]) + "); the others held at their mean."
        + (" KL bottleneck, nats per component: " + ", ".join(f"{k:.3f}" for k in distilled["message_kl"]) + "."
           if "message_kl" in distilled else ""),
        "",
        "R² of each formula against the MLP it replaces, on the split it was fitted on (early stop) and on "
        + ", ".join(held) + "; the whole distilled layer against the MLP layer: "
        + ", ".join(f"{s} {_fmt(v)}" for s, v in distilled["layer_r2"].items()) + ".",
        "",
        "| function | output | formula | complexity | R² fit | " + " | ".join(f"R² {s}" for s in held) + " |",
        "|---|---|---|---|---|" + "---|" * len(held),
    ]
    for edge in distilled["edges"]:
        for c in edge["components"]:
            if c.get("held_constant"):
                continue
            lines.append(f"| phi_e {edge['sender']}->{edge['receiver']} | m{c['component']} | `{c['expression']}` | "
                         f"{c['complexity']} | {_fmt(c['r2_fit'])} | "
                         + " | ".join(_fmt(c.get(f"r2_{s}")) for s in held) + " |")
    for node in distilled["nodes"]:
        for o in node["outputs"]:
            lines.append(f"| phi_v {node['joint']} | out{o['channel']} | `{o['expression']}` | {o['complexity']} | "
                         f"{_fmt(o['r2_fit'])} | " + " | ".join(_fmt(o.get(f"r2_{s}")) for s in held) + " |")
    return "\n".join(lines) + "\n"


def write(distilled: dict[str, Any], run: str | os.PathLike) -> Path:
    """Write ``distilled.json`` and ``distilled.md`` of the fit in ``run`` into its ``distilled/``
    (:func:`output_folder`), each whole or not at all; returns the path of ``distilled.json``."""
    folder = output_folder(run)
    folder.mkdir(exist_ok=True)
    for name, text in ((DISTILLED, json.dumps(distilled, indent=1)), (REPORT, report(distilled))):
        tmp = folder / f".{name}.tmp"
        tmp.write_text(text)
        tmp.replace(folder / name)
    (folder / PROGRESS).unlink(missing_ok=True)
    return folder / DISTILLED
