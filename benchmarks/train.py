"""Training throughput (graphs/s) of GraphMatic: DE / RG x neighbour / full on 3 and 6 DOF.

For each family (``dof3``, ``dof6``) one dataset is generated (``generate_dataset``, ``--samples-per-config``
per configuration, no validation samples) into a temporary folder, removed afterwards, or into ``--root``
(kept and reused). Its ``train`` split is loaded as ``ManipulatorGraphs`` in each mode (``de``, ``rg``) and
connectivity (``neighbour``, ``full``) and batched by ``fast_loader(..., shuffle=True, drop_last=True)``,
so every step sees a full batch of ``--batch-size`` graphs (paper: 5000). The per-step cost does not
depend on the dataset size, so a small dataset suffices; the loader is restarted (reshuffled) whenever
an epoch runs out.

The model is the real ``GraphMaticModule`` at the paper's sizes: 2 hidden layers x 32 units for 3 DOF,
4 x 35 for 6 DOF, message size 6. A step is: fetch the next fast batch, forward, MSE loss, backward,
AdamW step and one-cycle scheduler step (``_common.TrainStep``; Lightning's logging, R2 metric update
and callbacks are not included). After ``--warmup`` untimed steps, ``--steps`` steps are timed end to
end; ``<name>_graphs_per_s`` is the graphs of the timed steps over their wall time, ``<name>_step_ms``
the mean time of a step and ``<name>_load_ms`` the part of it spent fetching the batch. Names are
``<mode>_<n|f>_<dof>_<layers>_<units>``, e.g. ``rg_n_3_2_32``, ``de_f_6_4_35``.

Paper-scale epoch of RG-N-3-2-32: 9 training configurations x 500,000 samples x 0.8 (the rest is the
early-stop split) = 3,600,000 graphs = 720 steps of 5000. ``rg_n_3_2_32_epoch_s_paper_scale`` is
720 x the measured ``rg_n_3_2_32_step_ms`` (``epoch_extrapolated: true``). With ``--epoch-scale`` the
script instead times that many consecutive steps of RG-N-3-2-32 (cycling the small dataset; or
``--epoch-steps`` of them, scaled up to 720 if fewer) and reports the measured time; the K-step
extrapolation is kept as ``rg_n_3_2_32_epoch_s_extrapolated``. Neither includes the early-stop
validation pass that ends a Lightning epoch.

Torch runs with ``torch.set_num_threads(--threads)`` (default 2); seeds are fixed (``--seed``).

    python benchmarks/train.py --json train.json
    python benchmarks/train.py --epoch-scale --json train_epoch.json
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import torch
from torch_geometric.data import Batch

from graphmatic_pl.data.graphs import ManipulatorGraphs, fast_loader
from graphmatic_pl.models.module import GraphMaticModule

try:
    from benchmarks import _common
except ImportError:  # run as a script: python benchmarks/train.py
    import _common

FAMILIES = ("dof3", "dof6")
MODES = ("de", "rg")
CONNECTIVITIES = ("neighbour", "full")
#: The paper's dof3 training set per epoch: 9 training configurations x 500,000 samples x 0.8.
PAPER_EPOCH_GRAPHS = 9 * 500_000 * 8 // 10


def batches(dataset: ManipulatorGraphs, batch_size: int, seed: int) -> Iterator[Batch]:
    """Full fast batches of ``dataset`` for ever, reshuffled every epoch (iterator creation included)."""
    loader = fast_loader(dataset, batch_size=batch_size, shuffle=True, seed=seed, drop_last=True)
    while True:
        yield from loader


def run_steps(step: _common.TrainStep, source: Iterator[Batch], count: int) -> dict[str, float]:
    """Time ``count`` consecutive steps (batch fetch + training step); totals in seconds."""
    graphs = 0
    load = 0.0
    loss = math.nan
    start = time.perf_counter()
    for _ in range(count):
        before = time.perf_counter()
        batch = next(source)
        load += time.perf_counter() - before
        loss = step(batch)
        graphs += batch.num_graphs
    seconds = time.perf_counter() - start
    return {"seconds": seconds, "load_seconds": load, "graphs": graphs, "loss": loss}


def benchmark(dataset: ManipulatorGraphs, batch_size: int, layers: int, units: int, warmup: int, steps: int,
              seed: int, epoch_steps: int = 0) -> dict[str, Any]:
    """Throughput of ``steps`` timed steps after ``warmup``; then ``epoch_steps`` more timed as one run."""
    torch.manual_seed(seed)
    module = GraphMaticModule(node_channels=dataset.num_node_features,
                              edge_channels=dataset.num_edge_features, hidden_layers=layers,
                              hidden_units=units)
    step = _common.TrainStep(module)
    source = batches(dataset, batch_size, seed)
    first = next(source)
    run_steps(step, source, warmup)
    timed = run_steps(step, source, steps)
    out: dict[str, Any] = {
        "graphs_per_s": timed["graphs"] / timed["seconds"],
        "step_ms": 1000 * timed["seconds"] / steps,
        "load_ms": 1000 * timed["load_seconds"] / steps,
        "loss": timed["loss"],
        "nodes_per_batch": first.num_nodes,
        "edges_per_batch": first.num_edges,
        "parameters": sum(p.numel() for p in module.parameters()),
    }
    if epoch_steps:
        epoch = run_steps(step, source, epoch_steps)
        out.update(epoch_seconds=epoch["seconds"], epoch_steps=epoch_steps)
    return out


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--samples-per-config", type=int, default=20_000, help="accepted samples per config")
    parser.add_argument("--configs", type=int, default=10, help="configurations (one is extrapolation)")
    parser.add_argument("--steps", type=int, default=20, help="timed optimizer steps per model")
    parser.add_argument("--warmup", type=int, default=3, help="untimed optimizer steps before the timing")
    parser.add_argument("--batch-size", type=int, default=_common.PAPER_BATCH, help="graphs per step")
    parser.add_argument("--epoch-scale", action="store_true",
                        help="time a paper-scale epoch's worth of RG-N-3-2-32 steps instead of extrapolating")
    parser.add_argument("--epoch-steps", type=int, default=None,
                        help="with --epoch-scale: steps to time (default: a whole paper-scale epoch)")
    parser.add_argument("--root", type=Path, default=None,
                        help="data root to generate into and keep (default: a temporary folder, removed)")
    parser.add_argument("--workers", type=int, default=1, help="generator processes")
    parser.add_argument("--seed", type=int, default=0, help="generation, shuffling and model seed")
    parser.add_argument("--threads", type=int, default=2, help="torch.set_num_threads")
    parser.add_argument("--json", type=Path, default=None, help="write the figures to this JSON file")
    args = parser.parse_args(argv)
    if args.steps < 1 or args.warmup < 0 or args.batch_size < 1:
        parser.error("--steps and --batch-size must be >= 1, --warmup >= 0")
    paper_steps = math.ceil(PAPER_EPOCH_GRAPHS / args.batch_size)
    epoch_steps = 0
    if args.epoch_scale:
        epoch_steps = paper_steps if args.epoch_steps is None else args.epoch_steps
        if not 1 <= epoch_steps <= paper_steps:
            parser.error(f"--epoch-steps {epoch_steps}: expected 1 to {paper_steps}")

    threads = _common.set_threads(args.threads)
    result: dict[str, Any] = {}
    details: dict[str, Any] = {}
    with _common.data_root(args.root) as root:
        for family in FAMILIES:
            start = time.perf_counter()
            folder = _common.generate(family, args.samples_per_config, args.configs, args.seed, root,
                                      args.workers)
            details[f"{family}_generate_seconds"] = time.perf_counter() - start
            for mode in MODES:
                for connectivity in CONNECTIVITIES:
                    dataset = ManipulatorGraphs(folder, "train", mode=mode, connectivity=connectivity)
                    if len(dataset) < args.batch_size:
                        raise SystemExit(f"{family}: {len(dataset)} training graphs, fewer than one batch of "
                                         f"{args.batch_size}; raise --samples-per-config")
                    layers, units = _common.paper_model_size(dataset.num_joints)
                    name = f"{mode}_{connectivity[0]}_{dataset.num_joints}_{layers}_{units}"
                    extra = epoch_steps if name == "rg_n_3_2_32" else 0
                    run = benchmark(dataset, args.batch_size, layers, units, args.warmup, args.steps,
                                    args.seed, extra)
                    result[f"{name}_graphs_per_s"] = run.pop("graphs_per_s")
                    details.update({f"{name}_{key}": value for key, value in run.items()})
                    details[f"{name}_train_graphs"] = len(dataset)
                    print(f"  {name}: {result[f'{name}_graphs_per_s']:,.0f} graphs/s, "
                          f"{run['step_ms']:.1f} ms/step (load {run['load_ms']:.2f} ms)", file=sys.stderr,
                          flush=True)

    step_ms = details["rg_n_3_2_32_step_ms"]
    extrapolated = paper_steps * step_ms / 1000
    result["rg_n_3_2_32_step_ms"] = step_ms
    if args.epoch_scale:
        measured = details.pop("rg_n_3_2_32_epoch_seconds")
        result["rg_n_3_2_32_epoch_s_paper_scale"] = measured * paper_steps / epoch_steps
        result["rg_n_3_2_32_epoch_s_extrapolated"] = extrapolated
        result["rg_n_3_2_32_epoch_s_measured"] = measured
        result["epoch_extrapolated"] = epoch_steps < paper_steps
        result["epoch_method"] = (f"timed {epoch_steps} consecutive steps of {args.batch_size} graphs"
                                  + (f", scaled to {paper_steps}" if epoch_steps < paper_steps else ""))
    else:
        result["rg_n_3_2_32_epoch_s_paper_scale"] = extrapolated
        result["epoch_extrapolated"] = True
        result["epoch_method"] = (f"{paper_steps} steps x rg_n_3_2_32_step_ms "
                                  f"(mean of {args.steps} timed steps)")
    result.update({
        "epoch_paper_graphs": PAPER_EPOCH_GRAPHS,
        "epoch_paper_steps": paper_steps,
        "epoch_includes": "training steps only (batch fetch, forward, loss, backward, AdamW); "
                          "no early-stop validation pass, no Lightning overhead",
        "batch_size": args.batch_size,
        "steps": args.steps,
        "warmup": args.warmup,
        "samples_per_config": args.samples_per_config,
        "configs": args.configs,
        "seed": args.seed,
        "torch_threads_requested": args.threads,
        **details,
        **_common.context(),
    })
    result["torch_threads"] = threads
    _common.write_json(args.json, result)
    rates = [v for k, v in result.items() if k.endswith("_graphs_per_s")]
    how = "extrapolated" if result["epoch_extrapolated"] else "measured"
    print(f"train: {len(rates)} models, {min(rates):,.0f} to {max(rates):,.0f} graphs/s at batch "
          f"{args.batch_size}; RG-N-3-2-32 {step_ms:.1f} ms/step, paper-scale epoch "
          f"{result['rg_n_3_2_32_epoch_s_paper_scale']:.1f} s ({how}), {threads} threads", flush=True)
    return result


if __name__ == "__main__":
    main(sys.argv[1:])
