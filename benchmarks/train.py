"""Training throughput of GraphMatic: graphs/s, GFLOP/s and share of the GEMM peak, per model and setting.

Models (``--models``): ``<mode>_<n|f>_<dof>_<layers>_<units>`` at the paper's sizes, e.g. ``rg_n_3_2_32``,
``de_f_6_4_35``. Settings (``--variants``):

* ``eager``: the implementation before the fast path: PyG's ``propagate`` on the batch's edge list,
  float32 products by ``F.linear`` (MKL), the for-loop AdamW (``fused: false``), glibc's default ``malloc``;
* ``uniform``: :meth:`GraphMaticConv.forward_uniform` (node-major; phi_e's first layer as the layer's default
  ``first_layer`` says: gathered since a later session of issue 21, split before it) with ``F.linear``,
  fused AdamW and :func:`keep_freed_memory`;
* ``onednn``: the same with the products by oneDNN (:func:`onednn_linear`);
* ``onednn_glibc``: ``onednn`` with glibc's default ``malloc`` (no :func:`keep_freed_memory`);
* ``onednn_bf16``: the same with phi_e's hidden layers in bfloat16 (``model.message_precision=bf16``);
* ``compiled``: ``onednn`` with the fast path under ``torch.compile`` (``model.compile=true``);
* ``chunked``: ``uniform`` with both MLPs after their first layers run over blocks of 4096 rows (under the
  1 MiB of a "large" operand, below) and recomputed in the backward pass (``model.chunk_rows``,
  :func:`graphmatic_pl.models.kernels.chunked_mlp`); its FLOPs count the recomputation;
* ``autocast_bf16``: ``onednn`` with the whole step under ``torch.autocast(bfloat16)``, which is what
  Lightning's ``trainer.precision=bf16-mixed`` does;
* ``graph_terms``: ``default`` with the first layers' per-graph terms (the pose once per graph,
  :attr:`GraphMaticConv.graph_terms`);
* ``split_first``: ``default`` with phi_e's first layer split into its sender, receiver and edge blocks, the
  node blocks projected once per node (``GraphMaticConv.first_layer = "split"``, the default before a later
  session of issue 21) instead of one product on the gathered ``[v_i || v_j || e_ij]``;
* ``reference``: a plain eager PyTorch implementation of the same layer written here, outside the package
  (:class:`EagerReference`: ``cat([x_sender, x_receiver, e]) -> MLP -> index_add -> cat -> MLP`` of
  ``torch.nn.Linear``), torch's ``AdamW`` at its defaults (for-loop) and ``OneCycleLR``, glibc's ``malloc``:
  what a user writing the paper's layer by hand would run;
* ``default``: the setting every config trains with on this machine: ``configs/defaults.yaml``'s model section
  on ``GraphMaticModule``'s defaults (``message_precision="auto"`` and ``gemm="auto"`` resolved as training on this
  CPU resolves them).

Every setting builds its module from ``configs/defaults.yaml``'s model section, as ``fit`` does, with the
setting's options over it (AdamW's ``fused`` among them), and its optimizer and one-cycle schedule by the
module's own ``configure_optimizers`` (one epoch: the loader's batches).

Every (model, setting) runs in its own subprocess (so that ``malloc`` settings and compile caches do
not leak between settings), on one dataset per family generated first (``--samples-per-config`` per
configuration, no validation set), in full batches of ``--batch-size`` graphs reshuffled every epoch:
``--warmup`` untimed steps, then ``--steps`` timed ones; a step is fetch + forward + MSE + backward +
optimizer + schedule step (:class:`_common.TrainStep`; Lightning's logging is not included). Settings are run
``--repeats`` times, interleaved, and the median is reported.

FLOPs are counted by ``torch.utils.flop_counter.FlopCounterMode`` on one step of the setting (for
``compiled``, of the same step uncompiled): every product and convolution of forward and backward as
executed. ``<name>_<setting>_gflops`` is that count times steps per second; ``_peak_share`` divides it
by the GEMM peak of the setting's dtype (float32, or bfloat16 for ``onednn_bf16`` and
``autocast_bf16``), measured in the same run: ``gemm_fp32_gflops`` / ``gemm_bf16_gflops`` are the best
of square products of 1024-4096 (``torch.matmul``), ``gemm_fp32_onednn_gflops`` the same float32 products
by oneDNN, ``gemm_*_narrow_gflops`` the 150,000 x 35 x 35 product of a 6-DOF F hidden layer.

Keys: ``<name>_<setting>_graphs_per_s``, ``_gflops``, ``_peak_share``, ``_step_ms``, ``_cpu_ms`` (the process's CPU
time a step, all threads: less sensitive than the wall time to other jobs on a loaded machine);
``<name>_graphs_per_s``, ``<name>_gflops`` and ``<name>_peak_share`` (the default setting), ``<name>_speedup``
(default over eager) and ``<name>_speedup_reference`` (default over the plain eager reference), with
``<name>_speedup_reference_all``, the same ratio in each repeat (its two settings minutes apart: the ratio's
noise).

    python benchmarks/train.py --json train.json
    python benchmarks/train.py --models rg_f_6_4_35 rg_n_3_2_32 --variants eager default --json t.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import torch
import torch.utils._pytree
from torch.utils._python_dispatch import TorchDispatchMode

try:
    from benchmarks import _common
except ImportError:  # run as a script: python benchmarks/train.py
    import _common

MODELS = [f"{m}_{c}_{d}" for d in ("3_2_32", "6_4_35") for m in ("de", "rg") for c in ("n", "f")]
VARIANTS = {
    "eager": {"path": "propagate", "gemm": "aten", "message_precision": "32", "compile": False, "fused": False,
              "keep_memory": False, "autocast": False},
    "uniform": {"path": "uniform", "gemm": "aten", "message_precision": "32", "compile": False, "fused": True,
                "keep_memory": True, "autocast": False},
    "onednn": {"path": "uniform", "gemm": "onednn", "message_precision": "32", "compile": False, "fused": True,
               "keep_memory": True, "autocast": False},
    "onednn_glibc": {"path": "uniform", "gemm": "onednn", "message_precision": "32", "compile": False,
                     "fused": True, "keep_memory": False, "autocast": False},
    "onednn_bf16": {"path": "uniform", "gemm": "onednn", "message_precision": "bf16", "compile": False,
                    "fused": True, "keep_memory": True, "autocast": False},
    "compiled": {"path": "uniform", "gemm": "onednn", "message_precision": "32", "compile": True, "fused": True,
                 "keep_memory": True, "autocast": False},
    "chunked": {"path": "uniform", "gemm": "aten", "message_precision": "32", "compile": False, "fused": True,
                "keep_memory": True, "autocast": False, "chunk_rows": 4096},
    "autocast_bf16": {"path": "uniform", "gemm": "onednn", "message_precision": "32", "compile": False,
                      "fused": True, "keep_memory": True, "autocast": True},
    "graph_terms": {"graph_terms": True},  # the default's settings and these, filled in by the child
    "split_first": {"first_layer": "split"},
    "reference": {"path": "reference", "keep_memory": False, "compile": False, "autocast": False},
    "default": None,  # what the configs train with (defaults.yaml), filled in by the child
}
BF16 = ("onednn_bf16", "autocast_bf16")


def _parse(name: str) -> dict[str, Any]:
    mode, conn, dof, layers, units = name.split("_")
    return {"mode": mode, "connectivity": {"n": "neighbour", "f": "full"}[conn], "family": f"dof{dof}",
            "layers": int(layers), "units": int(units)}


# --- the child: one model, one setting ----------------------------------------------------------------

def child(spec: dict[str, Any]) -> dict[str, Any]:
    from torch.utils.flop_counter import FlopCounterMode

    from graphmatic_pl.data.graphs import ManipulatorGraphs, fast_loader
    from graphmatic_pl.models.kernels import keep_freed_memory

    torch.set_num_threads(spec["threads"])
    model = _parse(spec["model"])
    settings = spec["settings"]
    if settings is None or "path" not in settings:  # what the configs train with (and options over it)
        default = _common.configured_module()
        # "auto" precision and products resolved as training on this CPU resolves them
        settings = {"path": "uniform", "gemm": default.conv.gemm,
                    "message_precision": default.set_message_precision(torch.device("cpu")),
                    "compile": default.hparams.compile,
                    "fused": bool(_common.default_model_config()["optimizer"]["init_args"].get("fused")),
                    "keep_memory": True, "autocast": False, **(settings or {})}
    if settings["keep_memory"]:
        keep_freed_memory()
    dataset = ManipulatorGraphs(spec["folder"], "train", mode=model["mode"], connectivity=model["connectivity"])
    torch.manual_seed(spec["seed"])

    loader = fast_loader(dataset, batch_size=spec["batch_size"], shuffle=True, seed=spec["seed"], drop_last=True)

    def make_step(compile: bool) -> _common.TrainStep | ReferenceStep:
        torch.manual_seed(spec["seed"])
        if settings["path"] == "reference":
            return ReferenceStep(EagerReference(dataset.num_node_features, dataset.num_edge_features,
                                                model["layers"], model["units"]), steps_per_epoch=len(loader))
        module = _common.configured_module(
            node_channels=dataset.num_node_features, edge_channels=dataset.num_edge_features,
            hidden_layers=model["layers"], hidden_units=model["units"], gemm=settings["gemm"],
            message_precision=settings["message_precision"], compile=compile, optimizer_fused=settings["fused"],
            chunk_rows=settings.get("chunk_rows"))
        for conv in module.layers():
            conv.graph_terms = bool(settings.get("graph_terms"))
            conv.first_layer = settings.get("first_layer", conv.first_layer)
        return _common.TrainStep(module, steps_per_epoch=len(loader), autocast=settings["autocast"])

    def batches():
        epoch = 0
        while True:
            loader.sampler.set_epoch(epoch)
            for batch in loader:
                if settings["path"] in ("propagate", "reference"):
                    del batch.edge_template  # PyG's propagate on the edge list, as before the fast path
                yield batch
            epoch += 1

    source = batches()
    flops_step = make_step(False)
    with FlopCounterMode(display=False) as counter:
        flops_step(next(source))
    flops = counter.get_total_flops()
    moved = OperandBytes()
    with moved:
        flops_step(next(source))
    step = make_step(settings["compile"])
    start = time.perf_counter()
    for _ in range(spec["warmup"]):
        step(next(source))
    warmup = time.perf_counter() - start
    graphs = 0
    start, cpu = time.perf_counter(), time.process_time()
    for _ in range(spec["steps"]):
        batch = next(source)
        step(batch)
        graphs += batch.num_graphs
    seconds, cpu = time.perf_counter() - start, time.process_time() - cpu
    return {"graphs_per_s": graphs / seconds, "step_ms": 1000 * seconds / spec["steps"],
            "cpu_ms": 1000 * cpu / spec["steps"],
            "flops_per_step": flops, "gflops": flops * spec["steps"] / seconds / 1e9, "warmup_s": warmup,
            "bytes_per_step": moved.total, "large_bytes_per_step": moved.large, "settings": settings}


class EagerReference(torch.nn.Module):
    """The GraphMatic layer as a user would write it in plain eager PyTorch, outside the package: phi_e on
    ``cat([x_sender, x_receiver, e])`` of every edge, the messages summed into their receivers by ``index_add_``,
    phi_v on ``cat([x, aggregated])``; phi_e and phi_v ``Linear -> ReLU -> ... -> Linear`` of ``torch.nn``, the
    paper's sizes (``layers`` hidden layers of ``units``, messages of 6, one output)."""

    def __init__(self, node_channels: int, edge_channels: int, layers: int, units: int, messages: int = 6) -> None:
        super().__init__()

        def mlp(inputs: int, outputs: int) -> torch.nn.Sequential:
            sizes = [inputs] + [units] * layers
            blocks: list[torch.nn.Module] = []
            for a, b in zip(sizes[:-1], sizes[1:]):
                blocks += [torch.nn.Linear(a, b), torch.nn.ReLU()]
            return torch.nn.Sequential(*blocks, torch.nn.Linear(units, outputs))

        self.phi_e = mlp(2 * node_channels + edge_channels, messages)
        self.phi_v = mlp(node_channels + messages, 1)

    def forward(self, x: torch.Tensor, edge_index: torch.Tensor, edge_attr: torch.Tensor) -> torch.Tensor:
        sender, receiver = edge_index
        messages = self.phi_e(torch.cat([x[sender], x[receiver], edge_attr], dim=-1))
        aggregated = torch.zeros(x.shape[0], messages.shape[1], dtype=x.dtype).index_add_(0, receiver, messages)
        return self.phi_v(torch.cat([x, aggregated], dim=-1))[:, 0]


class ReferenceStep:
    """A training step of :class:`EagerReference`: forward, MSE on the angles, backward, torch's ``AdamW`` (for-loop,
    weight decay 0.01, the rate of ``configs/defaults.yaml``) and a ``OneCycleLR`` step."""

    def __init__(self, model: EagerReference, steps_per_epoch: int) -> None:
        self.model = model.train()
        self.optimizer = torch.optim.AdamW(model.parameters(), lr=0.002, weight_decay=0.01)
        self.scheduler = torch.optim.lr_scheduler.OneCycleLR(self.optimizer, max_lr=0.002,
                                                             total_steps=200 * steps_per_epoch)

    def __call__(self, batch: Any) -> float:
        self.optimizer.zero_grad(set_to_none=True)
        loss = torch.nn.functional.mse_loss(self.model(batch.x, batch.edge_index, batch.edge_attr), batch.y)
        loss.backward()
        self.optimizer.step()
        self.scheduler.step()
        return float(loss.detach())


class OperandBytes(TorchDispatchMode):
    """Bytes of every operand (inputs and outputs) of every ATen operation run under it: what a step would move
    to and from memory if no operand stayed in a cache (``total``), and the same counting only operands of at least
    ``large`` bytes (``large``; default 1 MiB, a core's L2 on the CPUs measured here), the better estimate of the
    memory traffic of a step whose small operands stay in the caches. A view counts its own size."""

    def __init__(self, large: int = 1 << 20) -> None:
        super().__init__()
        self.threshold, self.total, self.large = large, 0, 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        out = func(*args, **(kwargs or {}))
        flat = [*torch.utils._pytree.tree_leaves(args), *torch.utils._pytree.tree_leaves(kwargs or {}),
                *torch.utils._pytree.tree_leaves(out)]
        for t in flat:
            if isinstance(t, torch.Tensor) and t.device.type == "cpu":
                size = t.numel() * t.element_size()
                self.total += size
                if size >= self.threshold:
                    self.large += size
        return out


def memory_bandwidth(threads: int, megabytes: int = 512, reps: int = 10) -> dict[str, float]:
    """GB/s of a large copy (``dst.copy_(src)``: bytes read + written over the time) and of ``a + b -> c`` (three
    streams), the best of ``reps``: the memory roofline's slope."""
    torch.set_num_threads(threads)
    n = megabytes * (1 << 20) // 4
    a, b, c = torch.randn(n), torch.randn(n), torch.empty(n)
    best = {"copy": 0.0, "add": 0.0}
    for _ in range(reps):
        start = time.perf_counter()
        c.copy_(a)
        best["copy"] = max(best["copy"], 2 * 4 * n / (time.perf_counter() - start) / 1e9)
        start = time.perf_counter()
        torch.add(a, b, out=c)
        best["add"] = max(best["add"], 3 * 4 * n / (time.perf_counter() - start) / 1e9)
    return {"memory_copy_gbs": best["copy"], "memory_add_gbs": best["add"]}


def gemm_peaks(threads: int, sizes: tuple[int, ...] = (1024, 2048, 4096)) -> dict[str, float]:
    """GFLOP/s of square products of ``sizes`` (float32, bfloat16, float32 by oneDNN; the best size) and of the
    narrow one."""
    from graphmatic_pl.models.kernels import onednn_linear

    torch.set_num_threads(threads)

    def rate(fn, flops: float, reps: int = 10) -> float:
        for _ in range(2):
            fn()
        start = time.perf_counter()
        for _ in range(reps):
            fn()
        return flops * reps / (time.perf_counter() - start) / 1e9

    out: dict[str, float] = {}
    for dtype, key in ((torch.float32, "fp32"), (torch.bfloat16, "bf16")):
        best = 0.0
        for size in sizes:
            a, b = torch.randn(size, size).to(dtype), torch.randn(size, size).to(dtype)
            best = max(best, rate(lambda a=a, b=b: a @ b, 2 * size ** 3, reps=3 if size >= 4096 else 10))
        out[f"gemm_{key}_gflops"] = best
        x, w = torch.randn(150_000, 35).to(dtype), torch.randn(35, 35).to(dtype)
        out[f"gemm_{key}_narrow_gflops"] = rate(lambda x=x, w=w: x @ w.t(), 2 * 150_000 * 35 * 35, reps=30)
    best = 0.0
    for size in sizes:
        a, b = torch.randn(size, size), torch.randn(size, size)
        best = max(best, rate(lambda a=a, b=b: onednn_linear(a, b), 2 * size ** 3, reps=3 if size >= 4096 else 10))
    out["gemm_fp32_onednn_gflops"] = best
    x, w = torch.randn(150_000, 35), torch.randn(35, 35)
    out["gemm_fp32_onednn_narrow_gflops"] = rate(lambda: onednn_linear(x, w), 2 * 150_000 * 35 * 35, reps=30)
    out.update(memory_bandwidth(threads))
    return out


def _run_child(payload: dict[str, Any]) -> dict[str, Any]:
    out = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child", json.dumps(payload)],
                         capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"benchmark child failed: {payload.get('model')} {payload.get('variant')}\n"
                         f"{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--models", nargs="+", default=MODELS, help="models to time")
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS),
                        help="settings to time")
    parser.add_argument("--samples-per-config", type=int, default=20_000, help="accepted samples per config")
    parser.add_argument("--configs", type=int, default=10, help="configurations (one is extrapolation)")
    parser.add_argument("--steps", type=int, default=30, help="timed optimizer steps per model and setting")
    parser.add_argument("--warmup", type=int, default=5, help="untimed steps first (compilation happens here)")
    parser.add_argument("--repeats", type=int, default=3, help="interleaved repetitions; the median is reported")
    parser.add_argument("--batch-size", type=int, default=_common.PAPER_BATCH, help="graphs per step")
    parser.add_argument("--root", type=Path, default=None,
                        help="data root to generate into and keep (default: a temporary folder, removed)")
    parser.add_argument("--seed", type=int, default=0, help="generation, shuffling and model seed")
    parser.add_argument("--threads", type=int, default=2, help="torch.set_num_threads")
    parser.add_argument("--gemm-sizes", type=int, nargs="+", default=[1024, 2048, 4096],
                        help="square product sizes of the GEMM peak (the best is reported)")
    parser.add_argument("--json", type=Path, default=None, help="write the figures to this JSON file")
    parser.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child is not None:
        payload = json.loads(args.child)
        result = gemm_peaks(payload["threads"], tuple(payload["sizes"])) if payload.get("peaks") else child(payload)
        print(json.dumps(result))
        return result
    for name in args.models:
        try:
            _parse(name)
        except (ValueError, KeyError):
            parser.error(f"--models {name}: expected <de|rg>_<n|f>_<dof>_<layers>_<units>, e.g. rg_n_3_2_32")

    result: dict[str, Any] = {}
    details: dict[str, Any] = {}
    runs: dict[tuple[str, str], list[dict[str, Any]]] = {}
    with _common.data_root(args.root) as root:
        folders = {}
        for family in sorted({_parse(m)["family"] for m in args.models}):
            folders[family] = str(_common.generate(family, args.samples_per_config, args.configs, args.seed, root))
        peaks = [_run_child({"peaks": True, "threads": args.threads, "sizes": args.gemm_sizes})]
        for repeat in range(args.repeats):
            for name in args.models:
                for variant in args.variants:
                    payload = {"model": name, "variant": variant, "settings": VARIANTS[variant],
                               "folder": folders[_parse(name)["family"]], "batch_size": args.batch_size,
                               "steps": args.steps, "warmup": args.warmup, "seed": args.seed,
                               "threads": args.threads}
                    run = _run_child(payload)
                    runs.setdefault((name, variant), []).append(run)
                    print(f"  [{repeat + 1}/{args.repeats}] {name} {variant}: {run['graphs_per_s']:,.0f} graphs/s, "
                          f"{run['gflops']:.1f} GFLOP/s", file=sys.stderr, flush=True)
            peaks.append(_run_child({"peaks": True, "threads": args.threads, "sizes": args.gemm_sizes}))
    for key in peaks[0]:
        result[key] = statistics.median(p[key] for p in peaks)
    for (name, variant), values in runs.items():
        rate = statistics.median(v["graphs_per_s"] for v in values)
        gflops = statistics.median(v["gflops"] for v in values)
        settings = values[0]["settings"]
        # a setting built on the default's (VARIANTS without a "path", as the child reads them) has its precision
        from_default = VARIANTS[variant] is None or "path" not in VARIANTS[variant]
        bf16 = variant in BF16 or (from_default and settings["message_precision"] == "bf16")
        peak = result["gemm_bf16_gflops" if bf16 else "gemm_fp32_gflops"]
        result[f"{name}_{variant}_graphs_per_s"] = rate
        result[f"{name}_{variant}_gflops"] = gflops
        result[f"{name}_{variant}_peak_share"] = gflops / peak
        result[f"{name}_{variant}_step_ms"] = statistics.median(v["step_ms"] for v in values)
        result[f"{name}_{variant}_cpu_ms"] = statistics.median(v["cpu_ms"] for v in values)
        details[f"{name}_{variant}_flops_per_step"] = values[0]["flops_per_step"]
        # the memory roofline: bytes a step moves against what the measured bandwidth moves in its time
        result[f"{name}_{variant}_bytes_per_step"] = values[0]["bytes_per_step"]
        result[f"{name}_{variant}_large_bytes_per_step"] = values[0]["large_bytes_per_step"]
        step_s = result[f"{name}_{variant}_step_ms"] / 1000
        result[f"{name}_{variant}_large_gbs"] = values[0]["large_bytes_per_step"] / step_s / 1e9
        result[f"{name}_{variant}_bandwidth_share"] = result[f"{name}_{variant}_large_gbs"] / result["memory_add_gbs"]
        details[f"{name}_{variant}_warmup_s"] = statistics.median(v["warmup_s"] for v in values)
        details[f"{name}_{variant}_all_graphs_per_s"] = [v["graphs_per_s"] for v in values]
        if variant == "default":
            result[f"{name}_graphs_per_s"] = rate
            result[f"{name}_gflops"] = gflops
            result[f"{name}_peak_share"] = gflops / peak
            details[f"{name}_default_settings"] = settings
    for name in args.models:
        if (name, "default") in runs and (name, "eager") in runs:
            result[f"{name}_speedup"] = result[f"{name}_default_graphs_per_s"] / result[f"{name}_eager_graphs_per_s"]
        if (name, "default") in runs and (name, "reference") in runs:
            result[f"{name}_speedup_reference"] = (result[f"{name}_default_graphs_per_s"]
                                                   / result[f"{name}_reference_graphs_per_s"])
            # each repeat's own ratio: the two settings ran minutes apart in it, so its spread is the ratio's noise
            pairs = zip(runs[(name, "default")], runs[(name, "reference")])
            result[f"{name}_speedup_reference_all"] = [d["graphs_per_s"] / r["graphs_per_s"] for d, r in pairs]
    result.update({"batch_size": args.batch_size, "steps": args.steps, "warmup": args.warmup,
                   "repeats": args.repeats, "samples_per_config": args.samples_per_config, "seed": args.seed,
                   "torch_threads_requested": args.threads, **details, **_common.context()})
    _common.write_json(args.json, result)
    print(f"GEMM peak: float32 {result['gemm_fp32_gflops']:.0f} GFLOP/s (oneDNN "
          f"{result['gemm_fp32_onednn_gflops']:.0f}), bfloat16 {result['gemm_bf16_gflops']:.0f} GFLOP/s")
    print(f"memory: copy {result['memory_copy_gbs']:.1f} GB/s, a + b -> c {result['memory_add_gbs']:.1f} GB/s")
    print(f"{'model':<14}{'setting':<15}{'graphs/s':>12}{'GFLOP/s':>10}{'of peak':>9}{'ms/step':>9}"
          f"{'MB >=1MiB':>11}{'GB/s':>7}{'of bw':>7}{'cpu ms':>8}")
    for name in args.models:
        for variant in args.variants:
            key = f"{name}_{variant}"
            print(f"{name:<14}{variant:<15}{result[key + '_graphs_per_s']:>12,.0f}{result[key + '_gflops']:>10.1f}"
                  f"{100 * result[key + '_peak_share']:>8.1f}%{result[key + '_step_ms']:>9.1f}"
                  f"{result[key + '_large_bytes_per_step'] / 1e6:>11.0f}{result[key + '_large_gbs']:>7.1f}"
                  f"{100 * result[key + '_bandwidth_share']:>6.0f}%{result[key + '_cpu_ms']:>8.1f}")
        if f"{name}_speedup" in result:
            print(f"{name:<14}{'speedup':<15}{result[name + '_speedup']:>11.2f}x")
        if f"{name}_speedup_reference" in result:
            each = result[name + "_speedup_reference_all"]
            print(f"{name:<14}{'vs reference':<15}{result[name + '_speedup_reference']:>11.2f}x"
                  f"  (repeat by repeat {min(each):.2f}-{max(each):.2f}x)")
    return result


if __name__ == "__main__":
    main(sys.argv[1:])
