"""Graphs per second of PyG's generic DataLoader vs. ``fast_loader`` on the same ManipulatorGraphs.

One dataset is generated (``generate_dataset``, no validation samples) into a temporary folder, removed
afterwards, or into ``--root`` (kept and reused); its ``train`` split is loaded as ``ManipulatorGraphs``
with the given ``--mode`` and ``--connectivity``. Then, with ``torch.set_num_threads(--threads)``:

* **PyG**: ``torch_geometric.loader.DataLoader(dataset, batch_size, shuffle=True)``, which builds one
  ``Data`` per graph (``dataset[i]``) and collates them with ``Batch.from_data_list``. It is slow, so
  only a bounded number of batches is timed: iteration stops after ``--pyg-batches`` batches or once
  ``--pyg-seconds`` have passed, whichever comes first (at least one batch). Iterator creation and the
  first batch are inside the timing, as in training.
* **fast**: ``fast_loader(dataset, batch_size=..., shuffle=True)``, which cuts each ``Batch`` from the
  stored tensors. After one warm-up batch, whole epochs are timed, repeated until ``--fast-seconds``
  have passed (at least one epoch).

``pyg_graphs_per_s`` and ``fast_graphs_per_s`` are graphs delivered divided by wall time; ``ratio`` is
fast / PyG. ``load_ms_per_batch`` is the fast loader's time for ``batch_size`` graphs. As a diagnostic,
``cut_graphs_per_s`` / ``cut_ms_per_batch`` time ``dataset.batch(index)`` alone on the chunks of shuffled
epochs (no DataLoader): the difference to ``load_ms_per_batch`` is the sampler and fetch overhead of the
``torch.utils.data.DataLoader`` inside ``fast_loader``.

**In memory**: ``graph_ms_per_batch`` is the median time of ``graph_batch`` (``graphmatic_pl.data.features``)
building the same ``batch_size`` graphs from tensors, as an IK query without a dataset does: per-sample D-H
rows (float64), stored poses and references; node and edge features are computed per call, not gathered
(``--train-steps`` timed calls after one warm-up).

**Training step**: forward + MSE loss + backward + AdamW step of ``GraphMaticModule`` (see
``_common.TrainStep``) on one fast batch of ``batch_size`` graphs, at the paper's model size (2 hidden
layers x 32 units for 3 DOF, 4 x 35 for 5 and 6 DOF); ``--train-warmup`` untimed steps, then the median
of ``--train-steps`` timed ones is ``train_step_ms``. ``load_fraction_of_step`` is
``load_ms_per_batch / train_step_ms`` (target <= 0.05).

    python benchmarks/loader.py --json loader.json
    python benchmarks/loader.py --family dof3 --connectivity full --json loader3.json
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import torch
from torch_geometric.loader import DataLoader

from graphmatic_pl.data.features import DH_FIELDS, graph_batch
from graphmatic_pl.data.graphs import ManipulatorGraphs, fast_loader
from graphmatic_pl.kinematics.family import Family

try:
    from benchmarks import _common
except ImportError:  # run as a script: python benchmarks/loader.py
    import _common


def time_pyg(dataset: ManipulatorGraphs, batch_size: int, max_batches: int,
             max_seconds: float) -> dict[str, Any]:
    """Graphs/s of PyG's DataLoader over at most ``max_batches`` batches or ``max_seconds`` seconds."""
    dataset[0]  # warm up the indexing path outside the timing
    graphs = batches = 0
    start = time.perf_counter()
    for batch in DataLoader(dataset, batch_size=batch_size, shuffle=True):
        graphs += batch.num_graphs
        batches += 1
        if batches >= max_batches or time.perf_counter() - start >= max_seconds:
            break
    seconds = time.perf_counter() - start
    return {"graphs_per_s": graphs / seconds, "graphs": graphs, "batches": batches, "seconds": seconds}


def time_fast(dataset: ManipulatorGraphs, batch_size: int, min_seconds: float, seed: int) -> dict[str, Any]:
    """Graphs/s of ``fast_loader`` over whole shuffled epochs, repeated for at least ``min_seconds``."""
    loader = fast_loader(dataset, batch_size=batch_size, shuffle=True, seed=seed)
    next(iter(loader))  # warm-up batch
    graphs = batches = epochs = 0
    start = time.perf_counter()
    while epochs == 0 or time.perf_counter() - start < min_seconds:
        for batch in loader:
            graphs += batch.num_graphs
            batches += 1
        epochs += 1
    seconds = time.perf_counter() - start
    return {"graphs_per_s": graphs / seconds, "graphs": graphs, "batches": batches, "epochs": epochs,
            "seconds": seconds}


def time_cut(dataset: ManipulatorGraphs, batch_size: int, min_seconds: float, seed: int) -> dict[str, Any]:
    """Graphs/s of ``dataset.batch`` alone on shuffled epochs' index chunks (no DataLoader, no sampler)."""
    generator = torch.Generator().manual_seed(seed)
    dataset.batch(torch.arange(min(batch_size, len(dataset))))  # warm-up batch
    graphs = epochs = 0
    start = time.perf_counter()
    while epochs == 0 or time.perf_counter() - start < min_seconds:
        for chunk in torch.randperm(len(dataset), generator=generator).split(batch_size):
            graphs += dataset.batch(chunk).num_graphs
        epochs += 1
    seconds = time.perf_counter() - start
    return {"graphs_per_s": graphs / seconds, "epochs": epochs}


def time_graph_batch(dataset: ManipulatorGraphs, batch_size: int, calls: int, seed: int) -> dict[str, Any]:
    """Median wall time (ms) of ``graph_batch`` on ``batch_size`` samples' D-H rows, poses and references."""
    index = torch.randperm(len(dataset), generator=torch.Generator().manual_seed(seed))[:batch_size]
    store, tables = dataset.store, dataset.chain_tables()
    rows = store["config_row"][index]
    dh = {k: tables[k][rows] for k in DH_FIELDS}
    theta_ref = store["theta_ref"][index] if dataset.mode == "rg" else None
    family = Family.from_dict(dataset.manifest["family"])

    def build():
        return graph_batch(dh, store["pose"][index], theta_ref, length=family, mode=dataset.mode,
                           connectivity=dataset.connectivity, edge_features=dataset.edge_features,
                           orientation=dataset.orientation)

    build()  # warm-up
    times = []
    for _ in range(calls):
        start = time.perf_counter()
        build()
        times.append(time.perf_counter() - start)
    return {"ms": 1000 * statistics.median(times)}


def time_train_step(dataset: ManipulatorGraphs, batch_size: int, hidden_layers: int, hidden_units: int,
                    warmup: int, steps: int, seed: int) -> dict[str, Any]:
    """Median wall time (ms) of a training step on one fast batch of ``batch_size`` graphs."""
    torch.manual_seed(seed)
    index = torch.randperm(len(dataset))[:batch_size]
    batch = dataset.batch(index)
    module = _common.configured_module(node_channels=dataset.num_node_features,
                                       edge_channels=dataset.num_edge_features, hidden_layers=hidden_layers,
                                       hidden_units=hidden_units)
    step = _common.TrainStep(module, steps_per_epoch=len(dataset) // batch_size)
    for _ in range(warmup):
        step(batch)
    times = []
    for _ in range(steps):
        start = time.perf_counter()
        step(batch)
        times.append(time.perf_counter() - start)
    return {"ms": 1000 * statistics.median(times), "min_ms": 1000 * min(times), "max_ms": 1000 * max(times),
            "graphs": batch.num_graphs, "nodes": batch.num_nodes, "edges": batch.num_edges}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--family", default="dof6", help="family name or YAML path")
    parser.add_argument("--samples-per-config", type=int, default=20_000, help="accepted samples per config")
    parser.add_argument("--configs", type=int, default=10, help="configurations (one is extrapolation)")
    parser.add_argument("--batch-size", type=int, default=5000, help="graphs per batch")
    parser.add_argument("--connectivity", choices=["neighbour", "full"], default="neighbour")
    parser.add_argument("--mode", choices=["de", "rg"], default="rg")
    parser.add_argument("--root", type=Path, default=None,
                        help="data root to generate into and keep (default: a temporary folder, removed)")
    parser.add_argument("--workers", type=int, default=1, help="generator processes")
    parser.add_argument("--seed", type=int, default=0, help="generation, shuffling and model seed")
    parser.add_argument("--threads", type=int, default=2, help="torch.set_num_threads")
    parser.add_argument("--pyg-batches", type=int, default=3, help="stop PyG timing after this many batches")
    parser.add_argument("--pyg-seconds", type=float, default=5.0, help="... or after this many seconds")
    parser.add_argument("--fast-seconds", type=float, default=1.0, help="repeat fast epochs for this long")
    parser.add_argument("--train-warmup", type=int, default=3, help="untimed training steps")
    parser.add_argument("--train-steps", type=int, default=10, help="timed training steps (median reported)")
    parser.add_argument("--hidden-layers", type=int, default=None, help="default: the paper's for the family")
    parser.add_argument("--hidden-units", type=int, default=None, help="default: the paper's for the family")
    parser.add_argument("--json", type=Path, default=None, help="write the figures to this JSON file")
    args = parser.parse_args(argv)
    if args.batch_size < 1 or args.pyg_batches < 1 or args.train_steps < 1:
        parser.error("--batch-size, --pyg-batches and --train-steps must be >= 1")

    threads = _common.set_threads(args.threads)
    torch.manual_seed(args.seed)
    with _common.data_root(args.root) as root:
        start = time.perf_counter()
        folder = _common.generate(args.family, args.samples_per_config, args.configs, args.seed, root,
                                  args.workers)
        dataset = ManipulatorGraphs(folder, "train", mode=args.mode, connectivity=args.connectivity)
        prepare_s = time.perf_counter() - start
        paper_layers, paper_units = _common.paper_model_size(dataset.num_joints)
        layers = args.hidden_layers or paper_layers
        units = args.hidden_units or paper_units

        torch.manual_seed(args.seed)
        pyg = time_pyg(dataset, args.batch_size, args.pyg_batches, args.pyg_seconds)
        fast = time_fast(dataset, args.batch_size, args.fast_seconds, args.seed)
        cut = time_cut(dataset, args.batch_size, args.fast_seconds, args.seed)
        memory = time_graph_batch(dataset, args.batch_size, args.train_steps, args.seed)
        train = time_train_step(dataset, args.batch_size, layers, units, args.train_warmup, args.train_steps,
                                args.seed)

    load_ms = 1000 * args.batch_size / fast["graphs_per_s"]
    result: dict[str, Any] = {
        "pyg_graphs_per_s": pyg["graphs_per_s"],
        "fast_graphs_per_s": fast["graphs_per_s"],
        "ratio": fast["graphs_per_s"] / pyg["graphs_per_s"],
        "load_ms_per_batch": load_ms,
        "train_step_ms": train["ms"],
        "load_fraction_of_step": load_ms / train["ms"],
        "family": args.family,
        "joints": dataset.num_joints,
        "mode": args.mode,
        "connectivity": args.connectivity,
        "samples_per_config": args.samples_per_config,
        "configs": args.configs,
        "train_graphs": len(dataset),
        "batch_size": args.batch_size,
        "hidden_layers": layers,
        "hidden_units": units,
        "seed": args.seed,
        "pyg_graphs_timed": pyg["graphs"],
        "pyg_batches_timed": pyg["batches"],
        "pyg_seconds": pyg["seconds"],
        "fast_graphs_timed": fast["graphs"],
        "fast_batches_timed": fast["batches"],
        "fast_epochs_timed": fast["epochs"],
        "fast_seconds": fast["seconds"],
        "cut_graphs_per_s": cut["graphs_per_s"],
        "cut_ms_per_batch": 1000 * args.batch_size / cut["graphs_per_s"],
        "cut_epochs_timed": cut["epochs"],
        "graph_ms_per_batch": memory["ms"],
        "train_step_min_ms": train["min_ms"],
        "train_step_max_ms": train["max_ms"],
        "train_step_graphs": train["graphs"],
        "train_step_nodes": train["nodes"],
        "train_step_edges": train["edges"],
        "train_steps_timed": args.train_steps,
        "prepare_seconds": prepare_s,
        **_common.context(),
    }
    result["torch_threads_requested"] = args.threads
    result["torch_threads"] = threads
    _common.write_json(args.json, result)
    print(f"{args.family} {args.mode}/{args.connectivity} batch {args.batch_size}: PyG "
          f"{result['pyg_graphs_per_s']:,.0f} graphs/s, fast {result['fast_graphs_per_s']:,.0f} graphs/s "
          f"(x{result['ratio']:,.0f}); load {load_ms:.2f} ms/batch = "
          f"{100 * result['load_fraction_of_step']:.1f} % "
          f"of a {train['ms']:.1f} ms training step ({layers}x{units}), {threads} threads; "
          f"in memory (graph_batch) {memory['ms']:.2f} ms/batch", flush=True)
    return result


if __name__ == "__main__":
    main(sys.argv[1:])
