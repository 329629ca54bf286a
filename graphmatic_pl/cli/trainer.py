"""LightningCLI of GraphMatic: ``fit``, ``validate``, ``test`` and ``predict`` on YAML configs.

* ``--config NAME`` with a bare name (``rg-n-5.yaml`` or ``rg-n-5``) resolves to the bundled ``configs/``.
* ``--split S`` is short for ``--data.test_split S`` (``early_stop``, ``validation`` or ``extrapolation``).
* ``configs/defaults.yaml`` (trainer, logger, callbacks) is read first by every subcommand.
* ``--test_after_fit true`` runs ``test`` on the best checkpoint when ``fit`` ends (the quickstart does).
* A fit records its start in its folder's ``run.json`` (:mod:`graphmatic_pl.run_folder`).
* ``test``, ``validate`` and ``predict`` without ``--ckpt_path`` use the best checkpoint of the most recent
  fit (the one launched last, by its ``run.json``): of the given config, or, without ``--config``, under
  ``runs/``, whose saved ``config.yaml`` then supplies every setting. They print which checkpoint they use
  and why that run.
* An evaluation of a fit's checkpoint, the test after ``fit`` included, writes into ``<fit>/eval/<command>-<split>/``
  (``-distilled`` appended under ``--distilled``), whatever the logger's ``save_dir``, ``name`` and ``version``;
  nothing but the fit writes the fit's own files (the rule: :mod:`graphmatic_pl.run_folder`). Of a checkpoint that
  is no fit's, it writes where the logger says, which may not be a fit's own part.
* ``fit --ckpt_path .../version_k/checkpoints/last.ckpt`` resumes that run in its own folder
  (``version_k``); ``fit --ckpt_path last`` is short for the ``last.ckpt`` of the config's most recent fit.
* Only the package's own table is printed after a test, not Lightning's (``verbose=False``).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
from lightning.pytorch.cli import ArgsType, LightningCLI, instantiate_class

from graphmatic_pl.config_files import DEFAULTS, bundled_config, config_folder
from graphmatic_pl.data.datamodule import GRAPH_SETTINGS, LEGACY_SETTINGS, GraphMaticDataModule
from graphmatic_pl.errors import UserInputError
from graphmatic_pl.models.module import GraphMaticModule
from graphmatic_pl.run_folder import (
    EVALUATIONS,
    best_checkpoint,
    evaluation_folder,
    fit_of_checkpoint,
    fit_owning,
    is_fit_folder,
    most_recent_fit,
    record_fit_start,
    why_most_recent,
)

__all__ = ["GraphMaticCLI", "cli_main", "main", "run_name"]

SUBCOMMANDS = ("fit", "validate", "test", "predict")
_EVALUATE = ("validate", "test", "predict")
#: ``--composed`` without ``--distilled``: refused on the command line (before a checkpoint is looked for) and in a
#: config file (once it is parsed)
_COMPOSED_NEEDS_DISTILLED = ("--composed: evaluates the composed expressions of a --distilled distilled.json; give "
                             "--distilled")
#: Where runs go unless the command line says otherwise (``trainer.logger.init_args.save_dir`` of defaults.yaml).
RUNS = "runs"
_SAVE_DIR = "--trainer.logger.init_args.save_dir"
_NAMED = ("best", "last", "hpc", "registry")  # the ckpt_path names Lightning resolves itself


def _describe(ckpt: Path, run: Path) -> str:
    """Which checkpoint of ``run`` an evaluation uses, and why that run."""
    if ckpt.name.startswith("best"):
        which = f"the best epoch of {run}"
    else:
        which = f"{ckpt.name} of {run}, which has no best-*.ckpt"
    return f"{which}; {why_most_recent(run)}"


def _option(args: Sequence[str], name: str) -> str | None:
    """The value of ``--name VALUE`` or ``--name=VALUE`` in ``args`` (the last one wins)."""
    value = None
    for i, arg in enumerate(args):
        if arg == name and i + 1 < len(args):
            value = args[i + 1]
        elif arg.startswith(f"{name}="):
            value = arg.split("=", 1)[1]
    return value


def _latest_run_arguments(args: list[str]) -> list[str]:
    """``--config`` and ``--ckpt_path`` of the most recent fit, for ``test`` / ``validate`` / ``predict``
    given neither."""
    root = Path(_option(args, _SAVE_DIR) or RUNS)
    folders = {c.parent for c in root.rglob("checkpoints") if c.is_dir()} if root.is_dir() else set()
    run = most_recent_fit(sorted(f for f in folders if (f / "config.yaml").is_file()))
    if run is None:
        raise UserInputError(f"{args[0]}: no checkpoint to use: no run with a checkpoint and a config.yaml under "
                             f"'{root}' (looked for {root}/**/checkpoints/*.ckpt); run 'fit' first or pass "
                             "--config and --ckpt_path")
    ckpt = best_checkpoint(run)
    print(f"{args[0]}: using checkpoint {ckpt} ({_describe(ckpt, run)}; settings from its config.yaml)",
          flush=True)
    return [args[0], "--config", str(run / "config.yaml"), f"--ckpt_path={ckpt}", *args[1:]]


def _has_config(args: Sequence[str]) -> bool:
    return any(a in ("--config", "-c") or a.startswith("--config=") for a in args)


def _distilled_arguments(args: list[str]) -> list[str]:
    """``--config`` and ``--ckpt_path`` of the run a ``--distilled`` file was distilled from, where not given."""
    from graphmatic_pl.symbolic.distill import load_distilled

    ckpt = load_distilled(_option(args, "--distilled"))[1]
    extra = []
    if not _has_config(args):
        extra += ["--config", str(ckpt.parent.parent / "config.yaml")]
    if _option(args, "--ckpt_path") is None:
        extra.append(f"--ckpt_path={ckpt}")
    print(f"{args[0]}: the distilled layer of {ckpt} in place of its MLPs", flush=True)
    return [args[0], *extra, *args[1:]]


def _rewrite(argv: Sequence[str]) -> list[str]:
    out, args = [], list(argv)
    composed = _option(args, "--composed")
    if composed is not None and composed.lower() not in ("false", "0", "no") and _option(args, "--distilled") is None:
        raise UserInputError(_COMPOSED_NEEDS_DISTILLED)
    if args and args[0] in _EVALUATE and _option(args, "--distilled") is not None:
        args = _distilled_arguments(args)
    if args and args[0] == "test" and _option(args, "--verbose") is None:
        args.insert(1, "--verbose=false")  # PoseMetrics prints the split's table; Lightning's repeats its keys
    if (args and args[0] in _EVALUATE and _option(args, "--ckpt_path") is None
            and not _has_config(args)
            and not any(a in ("-h", "--help", "--print_config") or a.startswith("--print_config") for a in args)):
        args = _latest_run_arguments(args)
    i = 0
    while i < len(args):
        arg = args[i]
        value = None
        if arg in ("--config", "-c", "--split") and i + 1 < len(args):
            value, i = args[i + 1], i + 1
        elif arg.startswith(("--config=", "--split=")):
            arg, value = arg.split("=", 1)
        if value is None:
            out.append(arg)
        elif arg == "--split":
            out.append(f"--data.test_split={value}")
        else:
            out += [arg, str(bundled_config(value))]
        i += 1
    return out


def _same(key: str, saved, current) -> bool:
    """Whether a checkpoint's data setting matches; families compare by D-H table, not by how they are named."""
    if key != "family" or saved == current:
        return saved == current
    from graphmatic_pl.kinematics.family import load_family

    try:
        return load_family(saved).digest() == load_family(current).digest()
    except UserInputError:
        return False


def _split(subcommand: str, config) -> str:
    """The split an evaluation runs on: ``validate`` the early-stop split, ``test`` and ``predict`` data.test_split."""
    return "early_stop" if subcommand == "validate" else str(config.data.test_split)


def _log_location(folder: Path) -> dict[str, str]:
    """The ``save_dir``, ``name`` and ``version`` that make Lightning's loggers log into ``folder``
    (``save_dir/name/version``)."""
    return {"save_dir": str(folder.parent.parent), "name": folder.parent.name, "version": folder.name}


def _logger_into(logger, folder: Path):
    """A new instance of a configured logger (``class_path``, ``init_args``) that logs into ``folder``."""
    init_args = logger.get("init_args")
    init_args = init_args.as_dict() if hasattr(init_args, "as_dict") else dict(init_args or {})
    init_args.update(_log_location(folder))
    return instantiate_class((), {"class_path": logger["class_path"], "init_args": init_args})


def _logger_init_args(config):
    logger = config.trainer.get("logger")
    if logger is None or isinstance(logger, bool):
        return None
    return logger.get("init_args")


def run_name(config) -> str | None:
    """The logger name of a run: the first config file's name unless the configs name it.

    The first one, because later ``--config`` files are overlays of it (``--config rg-n-3-2-32 --config
    paper-schedule.yaml`` is a run of RG-N-3-2-32).
    """
    init_args = _logger_init_args(config)
    if init_args is None:
        return None
    name = init_args.get("name")
    configs = config.get("config") or []
    if name == "graphmatic" and configs:
        return Path(str(configs[0])).resolve().stem  # a short name links to its Table I row
    return name


def _effective_sampling(data) -> str | None:
    """The reading of the link-length rule a data config uses: its own, or its family file's."""
    if data.get("length_sampling"):
        return data["length_sampling"]
    from graphmatic_pl.kinematics.family import load_family

    try:
        return load_family(data["family"]).length_sampling
    except UserInputError:
        return None


class GraphMaticCLI(LightningCLI):
    """LightningCLI with GraphMatic's links, config lookup, checkpoint lookup and checks, run records,
    resuming in the run's own folder, evaluations in their fit's ``eval/``, and ``--test_after_fit``.

    Args:
        command: the command line to record in a fit's ``run.json`` (default: none).
        *args, **kwargs: those of ``LightningCLI``.
    """

    def __init__(self, *args: Any, command: Sequence[str] = (), **kwargs: Any) -> None:
        self.command = list(command)  # LightningCLI runs the subcommand inside __init__: set it first
        self._evaluation: Path | None = None  # the folder of an evaluation of a fit's checkpoint
        super().__init__(*args, **kwargs)

    def add_arguments_to_parser(self, parser) -> None:
        parser.link_arguments("data.num_node_features", "model.node_channels", apply_on="instantiate")
        parser.link_arguments("data.num_edge_features", "model.edge_channels", apply_on="instantiate")
        parser.link_arguments("data.num_joints", "model.joints", apply_on="instantiate")
        parser.link_arguments("data.num_pose_features", "model.pose_channels", apply_on="instantiate")
        parser.link_arguments("data.edge_length_columns", "model.length_columns", apply_on="instantiate")
        parser.link_arguments("data.feedback", "model.feedback", apply_on="parse")
        parser.add_argument("--test_after_fit", type=bool, default=False,
                            help="After fit, test the best checkpoint on data.test_split.")
        parser.add_argument("--distilled", type=str | None, default=None,
                            help="validate, test, predict: a distilled.json (written by distill); its expressions "
                                 "replace the model's phi_e and phi_v, the run is named <run>-distilled.")
        parser.add_argument("--composed", type=bool, default=False,
                            help="with --distilled: evaluate its composed IK expressions (distilled.json's \"ik\", "
                                 "one per joint, float64 sympy lambdify) in place of the layer, into "
                                 "<command>-<split>-composed.")

    def before_instantiate_classes(self) -> None:
        config = self.config[self.subcommand]
        if config.get("composed") and not config.get("distilled"):
            raise UserInputError(_COMPOSED_NEEDS_DISTILLED)
        if config.get("distilled") and self.subcommand not in _EVALUATE:
            raise UserInputError(f"--distilled: {self.subcommand} trains the MLPs; a distilled layer is for "
                                 "validate, test and predict")
        init_args = _logger_init_args(config)
        if init_args is not None and self._evaluation is not None:
            # An evaluation of a fit's checkpoint: into the fit's eval/<command>-<split>/ (_resolve_checkpoint).
            for key, value in _log_location(self._evaluation).items():  # a jsonargparse Namespace: item by item
                init_args[key] = value
        elif init_args is not None:
            name = run_name(config)
            init_args["name"] = f"{name}-distilled" if config.get("distilled") and name else name

    def _use_distilled(self) -> None:
        path = self.config[self.subcommand].get("distilled")
        if path:
            from graphmatic_pl.symbolic.distill import distilled_layer

            if self.config[self.subcommand].get("composed"):
                from graphmatic_pl.symbolic.distill import composed_layer

                self.model.use_symbolic(composed_layer(path))
            else:
                self.model.use_symbolic(distilled_layer(path))

    def _run_folders(self, config) -> tuple[Path, list[Path]]:
        """The folder of this config's runs and the fits' folders in it."""
        init_args = _logger_init_args(config)
        if init_args is None:
            raise UserInputError(f"{self.config.subcommand}: no --ckpt_path and no logger to find this config's "
                                 "runs by; pass --ckpt_path")
        base = Path(str(init_args.get("save_dir") or RUNS)) / str(run_name(config) or "")
        return base, sorted(f for f in base.iterdir() if f.is_dir() and is_fit_folder(f)) if base.is_dir() else []

    def _resolve_checkpoint(self, config) -> None:
        """Fill in ``ckpt_path`` where it was left out (evaluation) or given as ``last`` (fit), resume a run in
        its own folder, and keep an evaluation out of a fit's folder."""
        subcommand = self.config.get("subcommand")
        ckpt = config.get("ckpt_path")
        if subcommand in _EVALUATE and not ckpt:
            base, folders = self._run_folders(config)
            run = most_recent_fit(folders)
            if run is None:
                raise UserInputError(f"{subcommand}: no --ckpt_path, and no checkpoint of this config's runs "
                                     f"(looked for {base}/*/checkpoints/*.ckpt); run 'fit' first or pass "
                                     "--ckpt_path")
            config.ckpt_path = str(best_checkpoint(run))
            print(f"{subcommand}: using checkpoint {config.ckpt_path} ({_describe(Path(config.ckpt_path), run)})",
                  flush=True)
        elif subcommand == "fit" and ckpt == "last":
            base, folders = self._run_folders(config)
            run = most_recent_fit([f for f in folders if (f / "checkpoints" / "last.ckpt").is_file()])
            if run is None:
                raise UserInputError(f"--ckpt_path last: no run of this config to resume (looked for "
                                     f"{base}/*/checkpoints/last.ckpt)")
            config.ckpt_path = str(run / "checkpoints" / "last.ckpt")
        init_args = _logger_init_args(config)
        if subcommand == "fit" and config.get("ckpt_path") not in (None, *_NAMED):
            # Resuming a run of this config from its last.ckpt continues in its own folder (logs, checkpoints,
            # metrics); any other checkpoint starts a new run from those weights.
            path = Path(config.ckpt_path)
            base = self._run_folders(config)[0] if init_args is not None else None
            if (init_args is not None and init_args.get("version") is None and path.name == "last.ckpt"
                    and path.parent.name == "checkpoints" and path.parent.parent.parent.resolve() == base.resolve()):
                init_args["version"] = path.parent.parent.name
                print(f"fit: resuming {path} in {path.parent.parent}", flush=True)
        elif subcommand in _EVALUATE and config.get("ckpt_path") not in (None, *_NAMED):
            # An evaluation of a fit's checkpoint goes into that fit's eval/<command>-<split>/, whatever the
            # logger's save_dir, name and version (a resumed fit saves its version in its config.yaml, which a
            # bare `test` then reads): never among the fit's own files, never in a folder of its own elsewhere.
            fit = fit_of_checkpoint(config.ckpt_path)
            if fit is not None:
                folder = evaluation_folder(fit, subcommand, _split(subcommand, config),
                                           distilled=bool(config.get("distilled")),
                                           composed=bool(config.get("composed")))
                self._evaluation = folder  # the logger is pointed there in before_instantiate_classes
                if init_args is None:
                    config.trainer.default_root_dir = str(folder)
                print(f"{subcommand}: writing to {folder}", flush=True)

    def _check_checkpoint(self, config) -> None:
        """Refuse, before anything is built, a checkpoint that is missing, unreadable, or trained on other data
        (family, reading of the link-length rule, mode, connectivity, edge features, orientation input)."""
        ckpt = config.get("ckpt_path")
        if not ckpt:
            return
        if ckpt in _NAMED:
            if self.config.get("subcommand") == "fit":
                return
            raise UserInputError(f"--ckpt_path {ckpt}: names a checkpoint of the current fit only; "
                                 "pass the path of a checkpoint file")
        path = Path(ckpt)
        if not path.is_file():
            raise UserInputError(f"--ckpt_path '{ckpt}' does not exist")
        try:
            # weights_only, as LightningCLI reads it next: no arbitrary code runs from a foreign pickle.
            checkpoint = torch.load(path, map_location="cpu", weights_only=True)
            saved_data = (checkpoint.get("datamodule_hyper_parameters") or {}) if isinstance(checkpoint, dict) else {}
        except Exception as err:  # a truncated or foreign file: torch raises many kinds
            raise UserInputError(f"--ckpt_path '{ckpt}' is not a readable checkpoint ({type(err).__name__})") from None
        if not isinstance(checkpoint, dict) or "state_dict" not in checkpoint:
            raise UserInputError(f"--ckpt_path '{ckpt}' is not a Lightning checkpoint")
        # The model's sizes need no check: LightningCLI takes them from the checkpoint. The data's do.
        # Checkpoints from before data.edge_features (length_sampling, orientation) existed were trained with the
        # sender's link (the clipped link lengths, roll-pitch-yaw).
        if saved_data:
            saved_data = {**LEGACY_SETTINGS, **saved_data}
            saved_data["length_sampling"] = _effective_sampling(saved_data)
        keys = (*GRAPH_SETTINGS, "length_sampling")
        current = {k: _effective_sampling(config.data) if k == "length_sampling" else config.data[k] for k in keys}
        for key in keys:
            if key in saved_data and not _same(key, saved_data[key], current[key]):
                raise UserInputError(f"--ckpt_path '{ckpt}' was trained with data.{key}={saved_data[key]}, "
                                     f"but this run has data.{key}={current[key]}")

    # _compat.LIGHTNING_CLI_CKPT_HOOK: LightningCLI's private hook that reads the checkpoint to take the model's
    # hyperparameters from it, called in __init__ before the classes are built (tests/test_compat.py checks it).
    def _parse_ckpt_path(self) -> None:
        # Find the checkpoint where it was left out, and refuse a missing, corrupted or incompatible file first,
        # as one line.
        subcommand = self.config.get("subcommand")
        if subcommand in SUBCOMMANDS:
            self._resolve_checkpoint(self.config[subcommand])
            self._check_checkpoint(self.config[subcommand])
        super()._parse_ckpt_path()

    def before_fit(self) -> None:
        # Rank 0 only: under DDP every rank runs this CLI; the log folder is rank 0's.
        if self.trainer.logger is None or not self.trainer.is_global_zero:
            return
        log_dir = self.trainer.log_dir
        if log_dir:
            ckpt = self.config["fit"].get("ckpt_path")
            record_fit_start(Path(log_dir), self.command, None if ckpt in (None, *_NAMED) else ckpt)

    def after_fit(self) -> None:
        config = self.config[self.subcommand]
        if not config.get("test_after_fit"):
            return
        monitored = [c for c in self.trainer.checkpoint_callbacks if getattr(c, "monitor", None)]
        best = monitored[0].best_model_path if monitored else ""
        # Into the fit's eval/test-<split>/, as a later `test` of its checkpoint: a logger of its own there (the
        # fit's would append to the fit's events and rewrite its hparams.yaml), or, without a logger, that root.
        trainer, loggers, root = self.trainer, self.trainer.loggers, self.trainer._default_root_dir
        folder = evaluation_folder(Path(trainer.log_dir), "test", self.datamodule.hparams.test_split)
        logger = config.trainer.get("logger")
        if loggers and logger is not None and not isinstance(logger, bool):
            trainer.loggers = [_logger_into(one, folder) for one in (logger if isinstance(logger, list) else [logger])]
        else:
            trainer._default_root_dir = str(folder)  # Lightning 2.6: what Trainer.log_dir returns without loggers
        print(f"test: writing to {folder}", flush=True)
        try:
            # verbose=False: PoseMetrics prints the split's table; Lightning's would repeat its keys.
            trainer.test(self.model, datamodule=self.datamodule, ckpt_path=best or None, verbose=False)
        finally:
            trainer.loggers, trainer._default_root_dir = loggers, root

    def _keep_out_of_fit_folders(self) -> None:
        """Refuse an evaluation whose log folder is, or is inside, a fit's own part (``_resolve_checkpoint``
        sends that of a fit's checkpoint to the fit's ``eval/``; this catches the rest, a checkpoint that is no
        fit's: ``save_dir`` inside a run, no logger and ``default_root_dir`` a run)."""
        if not self.trainer.is_global_zero:
            return
        target = Path(self.trainer.log_dir or Path.cwd())
        folder = fit_owning(target)
        if folder is not None:
            raise UserInputError(f"{self.subcommand}: it would write into {folder}, the folder of a fit; pass "
                                 f"another --trainer.logger.init_args.save_dir (or version), outside it or under "
                                 f"its {EVALUATIONS}/")

    def before_validate(self) -> None:
        self._keep_out_of_fit_folders()
        self._use_distilled()

    def before_test(self) -> None:
        self._keep_out_of_fit_folders()
        self._use_distilled()

    def before_predict(self) -> None:
        self._keep_out_of_fit_folders()
        self._use_distilled()


def cli_main(args: ArgsType = None) -> GraphMaticCLI:
    """Run the CLI with ``args`` (``sys.argv[1:]`` when ``None``), as tests and ``__main__`` do."""
    command = list(sys.argv[1:] if args is None else args)
    if args is None:
        # Rewritten in place: LightningCLI warns when given both sys.argv and args, and DDP's launcher starts
        # the other ranks with sys.argv.
        sys.argv = [sys.argv[0], *_rewrite(sys.argv[1:])]
    else:
        args = _rewrite(args)
    defaults = [str(config_folder() / DEFAULTS)]
    # exit_on_error=False: parse errors are raised, and printed by graphmatic_pl.cli as one line.
    parser_kwargs: dict[str, Any] = {cmd: {"default_config_files": defaults, "exit_on_error": False}
                                     for cmd in SUBCOMMANDS}
    parser_kwargs["exit_on_error"] = False
    return GraphMaticCLI(
        GraphMaticModule,
        GraphMaticDataModule,
        args=args,
        parser_kwargs=parser_kwargs,
        save_config_kwargs={"overwrite": True},
        auto_configure_optimizers=False,
        command=command,
    )


def main(argv: Sequence[str]) -> int:
    """Run ``fit``, ``validate``, ``test`` or ``predict``; ``argv`` is the command line from the subcommand on."""
    from graphmatic_pl.models.kernels import keep_freed_memory

    keep_freed_memory()  # training allocates the same large activations every step
    args = list(argv)
    # The process's own command line goes through sys.argv (see cli_main); any other is passed as args.
    cli_main(None if args == sys.argv[1:] else args)
    return 0
