"""Fixtures shared by the test modules: tiny datasets of every bundled family, resolved bundled configs, two tiny
fits (RG and DE, 3 DOF) whose checkpoints the solver's and the distillation's tests load."""

from __future__ import annotations

import contextlib
import io
import os
import sys
import time
from pathlib import Path

import pytest
import yaml

# The package is imported inside the fixtures and helpers, not here: pytest-xdist's controller loads this file too
# and runs no test, and importing the CLI (torch, Lightning, PyG: about 7 s on 2 cores) there would hold every
# worker's start back by that long.

if os.environ.get("PYTEST_XDIST_WORKER"):
    # Under pytest-xdist (`-n 2`, README) each worker is one of the cores: one torch thread per worker, and per
    # subprocess fit it starts, instead of two threads each contending for both cores.
    import torch

    os.environ.setdefault("OMP_NUM_THREADS", "1")
    torch.set_num_threads(1)

_RESOLVED: dict[str, dict] = {}

#: A run of more tests than this (the fast set, the suite) compiles numba's kernels up front, split over the workers
#: (:func:`numba_kernels`); a run of a few files compiles only what its tests call, when they call it.
KERNELS_FROM_TESTS = 200


def _sixteen_poses(family: str):
    """A family's arm (its first draw of lengths), its limits, 16 joint vectors and their poses."""
    import numpy as np
    import torch

    from graphmatic_pl.ik import JointLimits
    from graphmatic_pl.kinematics import load_family
    from graphmatic_pl.kinematics.jacobian import dh_pose

    fam = load_family(family)
    table = fam.dh_table(fam.sample_link_lengths(np.random.default_rng(0)))
    dh = {k: torch.tensor(getattr(table, k)) for k in ("a", "d", "alpha", "theta_off")}
    limits = JointLimits.of_family(fam)
    truth = limits.sample(16, torch.Generator().manual_seed(0))
    return dh, limits, truth, *dh_pose(truth, **dh)


def _warm_refinement() -> None:
    """refine's two kernels: one target (serial) and a batch (parallel)."""
    from graphmatic_pl.ik import refine

    dh, limits, truth, position, rotation = _sixteen_poses("dof6")
    for size in (1, 16):
        refine(truth[:size] + 0.01, position[:size], rotation[:size], dh, limits)


def _warm_analytic() -> None:
    """The analytic backend's kernels (a batch in parallel, a few poses serially, one pose) and the multi-solution
    solver's farthest-point selection and merge."""
    import torch

    from graphmatic_pl.ik import analytic
    from graphmatic_pl.ik.solutions import distinct, full_turn, spread_out

    dh, limits, truth, position, rotation = _sixteen_poses("ur5")
    for size in (1, 2, 16) if analytic.AVAILABLE else ():  # EAIK is the optional `analytic` extra
        analytic.solve_analytic(position[:size], rotation[:size], dh, limits)
    spread_out(truth.reshape(2, 8, 6), 3, full_turn(limits))
    distinct(truth.reshape(2, 8, 6), torch.ones(2, 8, dtype=torch.bool), torch.zeros(2, 8, dtype=torch.float64),
             full_turn(limits))


def _defaults_once(get_defaults):
    """A subcommand parser's ``get_defaults``, computed once per argument and handed out as copies: jsonargparse
    loads and validates the default config files (configs/defaults.yaml) on every parse, half of a reused parser's
    parse time. The files do not change during a test run."""
    computed = {}

    def once(skip_validation: bool = False, **kwargs):
        key = (skip_validation, tuple(sorted(kwargs.items())))
        if key not in computed:
            computed[key] = get_defaults(skip_validation, **kwargs)
        return computed[key].clone()

    return once


@pytest.fixture(scope="session", autouse=True)
def one_cli_parser():
    """Every in-process ``GraphMaticCLI`` of a pytest run reuses one parser (per parser setting): building it
    (LightningCLI's ``setup_parser``, the signatures of Trainer, model and data for four subcommands) is most of a
    ``--print_config``'s time, and one parser parses any number of command lines. Everything else a command does
    (parsing, checks, instantiation, the run) is as ``python -m graphmatic_pl`` does it; subprocesses build their
    own; their default config files are read once (``_defaults_once``). tests/test_configs.py checks that a reused
    parser parses as a new one."""
    from graphmatic_pl.cli.trainer import GraphMaticCLI

    build = GraphMaticCLI.setup_parser
    built: dict[str, tuple] = {}

    def setup_parser(self, add_subcommands, main_kwargs, subparser_kwargs):
        key = repr((type(self), self.model_class, self.datamodule_class, self.trainer_class, self.trainer_defaults,
                    self.seed_everything_default, self.auto_configure_optimizers, add_subcommands, main_kwargs,
                    subparser_kwargs))
        if key not in built:
            build(self, add_subcommands, main_kwargs, subparser_kwargs)
            built[key] = (self.parser, getattr(self, "_subcommand_method_arguments", None),
                          getattr(self, "_subcommand_parsers", None))
            subcommands = getattr(self.parser, "_subcommands_action", None)
            for parser in (subcommands._name_parser_map.values() if subcommands else ()):
                parser.get_defaults = _defaults_once(parser.get_defaults)
        self.parser, arguments, parsers = built[key]
        if arguments is not None:
            self._subcommand_method_arguments, self._subcommand_parsers = arguments, parsers
        for parser in (self.parser, *(parsers or {}).values()):
            if hasattr(parser, "print_config"):  # left by a --print_config whose parse failed
                del parser.print_config

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(GraphMaticCLI, "setup_parser", setup_parser)
        yield


@pytest.fixture(scope="session", autouse=True)
def numba_kernels(request, tmp_path_factory):
    """numba's kernels compiled once for both workers, each worker half of them: on a fresh clone (an empty disk
    cache) every worker compiled all of them when its tests first called them, 25-30 s each; here worker ``i`` of
    ``N`` compiles the groups ``i, i + N, ...`` of :data:`_KERNEL_GROUPS` into the disk cache, marks each done in the
    run's shared temporary folder, then waits for the other workers' marks (a minute at most, then compiles itself)
    and loads their groups from the cache. With the cache warm it only loads (under a second). Only under
    pytest-xdist, and only for a run of more than :data:`KERNELS_FROM_TESTS` tests. A group that raises is left to
    the tests that call its kernels (each fails on it with its own error), not made an error of every test."""
    worker = os.environ.get("PYTEST_XDIST_WORKER")
    if not worker or len(request.session.items) <= KERNELS_FROM_TESTS:
        return
    from graphmatic_pl.ik import compiled

    if not compiled.AVAILABLE:
        return
    index, count = int(worker.removeprefix("gw")), int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "0"))
    shared = tmp_path_factory.getbasetemp().parent
    # without the worker count (or beyond it), every group: nobody else is known to compile them
    mine = [group for i, group in enumerate(_KERNEL_GROUPS) if index >= count or i % count == index]
    for group in [*mine, *(group for group in _KERNEL_GROUPS if group not in mine)]:  # its own first
        mark = shared / f"numba-{group.__name__}"
        if group not in mine:  # another worker's: wait for its mark, then load what it compiled
            deadline = time.monotonic() + 60
            while not mark.exists() and time.monotonic() < deadline:
                time.sleep(0.05)
        with contextlib.suppress(Exception):  # see the docstring: the tests that call its kernels report it
            group()
        mark.touch()


_KERNEL_GROUPS = (_warm_refinement, _warm_analytic)


def resolved_config(name: str, capsys=None) -> dict:
    """The whole config of a bundled config name as ``fit --print_config`` resolves it (cached)."""
    if name not in _RESOLVED:
        from graphmatic_pl.cli.trainer import cli_main

        out = io.StringIO()
        argv, sys.argv = sys.argv, ["graphmatic_pl"]
        try:
            with contextlib.redirect_stdout(out), pytest.raises(SystemExit):
                cli_main(["fit", "--config", name, "--print_config"])
        finally:
            sys.argv = argv
        _RESOLVED[name] = yaml.safe_load(out.getvalue())
    return _RESOLVED[name]


@pytest.fixture(scope="session")
def family_datasets(tmp_path_factory) -> dict[str, Path]:
    """A tiny dataset of each family a bundled config names: 3 configurations x 40 samples, 20 validation samples."""
    from graphmatic_pl.data.generate import GenerationSpec, generate_dataset
    from graphmatic_pl.kinematics import load_family

    root = tmp_path_factory.mktemp("families")
    return {name: generate_dataset(GenerationSpec(load_family(name), samples_per_config=40, configs=3,
                                                  validation_samples=20, validation_configs=2, seed=1),
                                   root, progress=False)
            for name in ("dof3", "dof5", "dof6", "ur5")}


def tiny_fit(tmp: Path, *extra: str) -> Path:
    """A two-epoch quickstart fit on 3 x 300 samples; returns its run folder."""
    args = ["fit", "--config", "quickstart", f"--data.root={tmp / 'data'}", "--data.samples_per_config=300",
            "--data.configs=3", "--data.validation_samples=60", "--data.validation_configs=2",
            "--data.batch_size=128", "--trainer.max_epochs=2", "--model.schedule_epochs=2", "--test_after_fit=false",
            f"--trainer.logger.init_args.save_dir={tmp / 'runs'}", "--trainer.enable_progress_bar=false",
            "--trainer.enable_model_summary=false", "--trainer.log_every_n_steps=1", *extra]
    from graphmatic_pl.cli.trainer import cli_main

    with pytest.MonkeyPatch.context() as patch, contextlib.redirect_stdout(io.StringIO()):
        patch.setattr(sys, "argv", ["graphmatic_pl"])
        cli_main(args)
    return tmp / "runs" / "quickstart" / "version_0"


@pytest.fixture(scope="session")
def rg_fit(tmp_path_factory) -> Path:
    return tiny_fit(tmp_path_factory.mktemp("rg"))


@pytest.fixture(scope="session")
def de_fit(tmp_path_factory) -> Path:
    return tiny_fit(tmp_path_factory.mktemp("de"), "--data.mode=de")


@pytest.fixture(scope="session")
def ik_fit(tmp_path_factory) -> Path:
    """A tiny generative DE fit: the winner-takes-all head with 4 hypotheses (model.head, issue 22)."""
    return tiny_fit(tmp_path_factory.mktemp("ik"), "--data.mode=de", "--model.target=sincos", "--model.head=wta",
                    "--model.hypotheses=4", "--model.pose_loss=1")


def fixed_family(name: str = "ur5e", **extra) -> dict:
    """A bundled robot's family as a dict (metres, radians) with its lengths fixed (``scale: 1``, one robot, which
    the ``collision`` and ``inertial`` keys need), updated by ``extra``."""
    from graphmatic_pl.kinematics import load_family

    raw = load_family(name).to_dict()
    raw["length_rule"] = {"sampling": "scale", "scale": [1, 1]}
    for row in raw["joints"]:
        row["scale"] = [1, 1]
    raw.update(extra)
    return raw


def run_main(args: list[str], capsys) -> tuple[int, str, str]:
    """``python -m graphmatic_pl ARGS`` in-process: (exit code, the last line of stderr, stdout)."""
    from graphmatic_pl.cli import main

    with pytest.raises(SystemExit) as info:
        main(args)
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    return info.value.code, err[-1] if err else "", captured.out
