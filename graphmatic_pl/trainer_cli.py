"""LightningCLI of GraphMatic: ``fit``, ``validate``, ``test`` and ``predict`` on YAML configs.

* ``--config NAME`` with a bare name (``rg-n-5.yaml`` or ``rg-n-5``) resolves to the bundled ``configs/``.
* ``--split S`` is short for ``--data.test_split S`` (``early_stop``, ``validation`` or ``extrapolation``).
* ``configs/defaults.yaml`` (trainer, logger, callbacks) is read first by every subcommand.
* ``--test_after_fit true`` runs ``test`` on the best checkpoint when ``fit`` ends (the quickstart does).
"""

from __future__ import annotations

from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import torch
from lightning.pytorch.cli import ArgsType, LightningCLI

from graphmatic_pl.data.datamodule import GraphMaticDataModule
from graphmatic_pl.errors import UserInputError
from graphmatic_pl.models.module import GraphMaticModule

__all__ = ["GraphMaticCLI", "cli_main", "bundled_config", "bundled_configs"]

SUBCOMMANDS = ("fit", "validate", "test", "predict")
_DEFAULTS = "defaults.yaml"


def _config_folder() -> Path:
    """The bundled ``configs/`` folder: the repository's in a source checkout, else the installed copy."""
    return Path(str(resources.files("graphmatic_pl") / "configs"))


def bundled_configs() -> list[str]:
    return sorted(p.name for p in _config_folder().glob("*.yaml") if p.name != _DEFAULTS)


def bundled_config(name: str) -> Path:
    """Resolve ``--config`` values: an existing path stays, a bare name is looked up in ``configs/``."""
    path = Path(name)
    if path.is_file():
        return path
    if path.parent == Path("."):
        for candidate in (name, f"{name}.yaml"):
            found = _config_folder() / candidate
            if found.is_file():
                return found
        raise UserInputError(f"unknown config '{name}': expected a YAML file or one of the bundled configs "
                             f"({', '.join(c[:-5] for c in bundled_configs())})")
    raise UserInputError(f"config file '{name}' does not exist")


def _rewrite(argv: Sequence[str]) -> list[str]:
    out, args = [], list(argv)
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


class GraphMaticCLI(LightningCLI):
    """LightningCLI with GraphMatic's links, config lookup, checkpoint checks and ``--test_after_fit``."""

    def add_arguments_to_parser(self, parser) -> None:
        parser.link_arguments("data.num_node_features", "model.node_channels", apply_on="instantiate")
        parser.link_arguments("data.num_edge_features", "model.edge_channels", apply_on="instantiate")
        parser.add_argument("--test_after_fit", type=bool, default=False,
                            help="After fit, test the best checkpoint on data.test_split.")

    def before_instantiate_classes(self) -> None:
        config = self.config[self.subcommand]
        logger = config.trainer.get("logger")
        configs = config.get("config") or []
        # Runs are named after their config file unless the config names them.
        if configs and logger is not None and not isinstance(logger, bool):
            init_args = logger.get("init_args")
            if init_args is not None and init_args.get("name") == "graphmatic":
                stem = Path(str(configs[-1])).resolve().stem  # a short name links to its Table I row
                init_args["name"] = stem

    def _check_checkpoint(self, config) -> None:
        """Refuse, before anything is built, a checkpoint that is missing, unreadable, or trained on another
        family, mode or connectivity."""
        ckpt = config.get("ckpt_path")
        if not ckpt:
            return
        if ckpt in ("best", "last", "hpc", "registry"):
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
        for key in ("family", "mode", "connectivity"):
            if key in saved_data and not _same(key, saved_data[key], config.data[key]):
                raise UserInputError(f"--ckpt_path '{ckpt}' was trained with data.{key}={saved_data[key]}, "
                                     f"but this run has data.{key}={config.data[key]}")

    def _parse_ckpt_path(self) -> None:
        # LightningCLI reads the checkpoint here to take the model's hyperparameters from it; a missing,
        # corrupted or incompatible file is refused first, as one line.
        subcommand = self.config.get("subcommand")
        if subcommand in SUBCOMMANDS:
            self._check_checkpoint(self.config[subcommand])
        super()._parse_ckpt_path()

    def after_fit(self) -> None:
        if self.config[self.subcommand].get("test_after_fit"):
            checkpoint = self.trainer.checkpoint_callback
            best = "best" if checkpoint is not None and checkpoint.best_model_path else None
            self.trainer.test(self.model, datamodule=self.datamodule, ckpt_path=best)


def cli_main(args: ArgsType = None) -> GraphMaticCLI:
    """Run the CLI with ``args`` (``sys.argv[1:]`` when ``None``), as tests and ``__main__`` do."""
    import sys

    if args is None:
        # Rewritten in place: LightningCLI warns when given both sys.argv and args.
        sys.argv = [sys.argv[0], *_rewrite(sys.argv[1:])]
    else:
        args = _rewrite(args)
    defaults = [str(_config_folder() / _DEFAULTS)]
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
    )
