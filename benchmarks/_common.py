"""Helpers shared by ``benchmarks/loader.py`` and ``benchmarks/train.py``.

* :func:`data_root`: a temporary data root (removed afterwards) or the user's ``--root`` (kept).
* :func:`generate`: a generated dataset (no validation set: neither benchmark reads it).
* :class:`TrainStep`: one optimizer step of :class:`GraphMaticModule` outside Lightning: forward, MSE
  loss, backward, AdamW step and one-cycle scheduler step, the optimizer built as
  ``GraphMaticModule.configure_optimizers`` builds it. Lightning's own per-step work (logging, the R2
  metric update, callbacks, hooks) is left out.
* :func:`context`: machine and library facts recorded with every result.
* :func:`open_split`: a split of a checkpoint's dataset, as its graphs (``benchmarks/ik.py`` and its every-solution
  part).
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from torch_geometric.data import Batch

from graphmatic_pl.data.generate import GenerationSpec, generate_dataset
from graphmatic_pl.experiments.runner import cpu_model  # re-exported: the benchmarks name the CPU too
from graphmatic_pl.kinematics.family import load_family
from graphmatic_pl.models.module import GraphMaticModule

__all__ = ["open_split", "PAPER_BATCH", "paper_model_size", "data_root", "generate", "TrainStep", "context",
           "write_json", "cpu_model", "set_threads"]

#: Graphs per training batch in the paper.
PAPER_BATCH = 5000


def open_split(ckpt: Path, split: str, root: str | None = None):
    """The graphs of ``split`` of a checkpoint's dataset, built with its data settings (the dataset generated first
    if missing; ``root``: another data root than the checkpoint's)."""
    from graphmatic_pl.data.datamodule import LEGACY_SETTINGS, GraphMaticDataModule
    from graphmatic_pl.data.graphs import ManipulatorGraphs

    saved = torch.load(ckpt, map_location="cpu", weights_only=True)["datamodule_hyper_parameters"]
    settings = {**LEGACY_SETTINGS, **{k: v for k, v in saved.items() if not k.startswith("_")}}
    if root is not None:
        settings["root"] = root
    data = GraphMaticDataModule(**settings)
    if not (data.folder / "manifest.json").is_file():
        data.prepare_data()
    return ManipulatorGraphs(data.folder, split, mode=settings["mode"], connectivity=settings["connectivity"],
                             edge_features=settings["edge_features"], orientation=settings["orientation"],
                             ref_range_deg=settings["ref_range_deg"], ref_seed=settings["ref_seed"],
                             feedback=settings["feedback"])


def paper_model_size(num_joints: int) -> tuple[int, int]:
    """The paper's (hidden_layers, hidden_units): 2 x 32 for 3 DOF, 4 x 35 for 5 and 6 DOF."""
    return (2, 32) if num_joints <= 3 else (4, 35)


def set_threads(threads: int) -> int:
    """``torch.set_num_threads(threads)``; returns what torch reports afterwards."""
    torch.set_num_threads(threads)
    return torch.get_num_threads()


def timed(run: Callable[[], Any], repeats: int) -> tuple[Any, float]:
    """The result of the last of ``repeats`` runs and the median of their wall times."""
    times, result = [], None
    for _ in range(repeats):
        started = time.perf_counter()
        result = run()
        times.append(time.perf_counter() - started)
    return result, float(np.median(times))


def context() -> dict[str, Any]:
    """Facts about the machine and the libraries that a timing depends on."""
    import torch_geometric

    return {
        "torch_threads": torch.get_num_threads(),
        "cpu_count": os.cpu_count(),
        "cpu_model": cpu_model(),
        "python": platform.python_version(),
        "torch_version": torch.__version__,
        "torch_geometric_version": torch_geometric.__version__,
    }


@contextmanager
def data_root(root: Path | None) -> Iterator[Path]:
    """``root`` itself (created if needed, kept), or a temporary folder that is removed afterwards."""
    if root is not None:
        root.mkdir(parents=True, exist_ok=True)
        yield root
        return
    tmp = Path(tempfile.mkdtemp(prefix="graphmatic-bench-"))
    try:
        yield tmp
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def generate(family: str, samples_per_config: int, configs: int, seed: int, root: Path,
             workers: int = 1) -> Path:
    """Generate (or find, under a kept ``--root``) a dataset without validation samples; its folder."""
    spec = GenerationSpec(load_family(family), samples_per_config=samples_per_config, configs=configs,
                          validation_samples=0, seed=seed)
    return generate_dataset(spec, root, workers=workers, progress=False)


def default_model_config() -> dict[str, Any]:
    """The model section of ``configs/defaults.yaml``, which every config trains with."""
    from importlib import resources

    return yaml.safe_load((resources.files("graphmatic_pl") / "configs" / "defaults.yaml").read_text())["model"]


def configured_module(**model_args: Any) -> Any:
    """A ``GraphMaticModule`` as ``fit`` builds it: :func:`default_model_config`, ``model_args`` over it
    (``optimizer_fused`` sets the optimizer's ``fused``), parsed and instantiated by jsonargparse."""
    from jsonargparse import ArgumentParser


    fused = model_args.pop("optimizer_fused", None)
    config = {**default_model_config(), **model_args}
    if fused is not None:
        optimizer = config["optimizer"]
        config["optimizer"] = {**optimizer, "init_args": {**optimizer.get("init_args", {}), "fused": fused}}
    parser = ArgumentParser(exit_on_error=False)
    parser.add_class_arguments(GraphMaticModule, "model")
    return parser.instantiate(parser.parse_object({"model": config})).model


class TrainStep:
    """One training step of a :class:`GraphMaticModule` outside Lightning: forward, the module's loss, backward, and the
    optimizer and schedule of the module's own ``configure_optimizers`` (no second copy of them).

    Args:
        module: the model.
        steps_per_epoch: optimizer steps of one epoch, for the one-cycle's length (its rate does not change the
            cost of a step).
        autocast: run forward and loss under ``torch.autocast(dtype=bfloat16)``, as Lightning's
            ``precision="bf16-mixed"`` does.
    """

    def __init__(self, module: Any, steps_per_epoch: int, autocast: bool = False) -> None:
        self.module = module.train()
        self.autocast = autocast
        configured = module.configure_optimizers(steps_per_epoch=steps_per_epoch)
        self.optimizer = configured["optimizer"]
        self.scheduler = configured["lr_scheduler"]["scheduler"]

    def __call__(self, batch: Batch) -> float:
        """Run one step on ``batch``; the loss before the step."""
        self.optimizer.zero_grad(set_to_none=True)
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=self.autocast):
            loss, _, _ = self.module.objective(batch)
            loss = loss.float()
        loss.backward()
        self.optimizer.step()
        self.scheduler.step()
        return float(loss.detach())


def write_json(path: Path | None, result: dict[str, Any]) -> None:
    """Write ``result`` to ``path`` (if given) as indented JSON."""
    if path is None:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=2) + "\n")
