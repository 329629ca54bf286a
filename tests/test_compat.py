"""The library internals ``graphmatic_pl._compat`` relies on: each test fails when an upgrade changes one."""

from __future__ import annotations

import inspect


def test_lightning_cli_still_reads_the_checkpoint_in_the_hook_graphmatic_overrides():
    from lightning.pytorch.cli import LightningCLI

    from graphmatic_pl._compat import LIGHTNING_CLI_CKPT_HOOK
    from graphmatic_pl.cli.trainer import GraphMaticCLI

    assert callable(getattr(LightningCLI, LIGHTNING_CLI_CKPT_HOOK, None))
    assert LIGHTNING_CLI_CKPT_HOOK in vars(GraphMaticCLI)
    # GraphMaticCLI fills in and checks ckpt_path there: it must run after parsing, before anything is built.
    init = inspect.getsource(LightningCLI.__init__)
    assert init.index("self.parse_arguments(") < init.index(f"self.{LIGHTNING_CLI_CKPT_HOOK}()") \
        < init.index("self.instantiate_classes()")


def test_config_errors_are_told_from_bugs():
    from jsonargparse import ArgumentError
    from lightning.fabric.utilities.exceptions import MisconfigurationException

    from graphmatic_pl._compat import is_user_config_error

    assert is_user_config_error(ArgumentError(None, "bad value"))
    assert is_user_config_error(MisconfigurationException("cannot run"))
    assert not is_user_config_error(ValueError("a bug"))


def test_checkpoint_callback_state_tells_the_two_model_checkpoints_apart():
    from lightning.pytorch.callbacks import EarlyStopping, ModelCheckpoint

    from graphmatic_pl._compat import checkpoint_callback_state

    # The keys Lightning itself writes for the two callbacks of configs/defaults.yaml (last one first).
    last = ModelCheckpoint(monitor=None, filename="last", save_top_k=1, enable_version_counter=False)
    best = ModelCheckpoint(monitor="early_stop/loss", mode="min", filename="best-{epoch}")
    stop = EarlyStopping(monitor="early_stop/loss")
    checkpoint = {"callbacks": {last.state_key: {"best_model_path": "last.ckpt"},
                                best.state_key: {"best_model_path": "best-epoch=3.ckpt"},
                                stop.state_key: {"stopped_epoch": 7}}}
    assert checkpoint_callback_state(checkpoint) == {"best_model_path": "best-epoch=3.ckpt"}
    assert checkpoint_callback_state(checkpoint, monitored=False) == {"best_model_path": "last.ckpt"}
    assert checkpoint_callback_state(checkpoint, "EarlyStopping") == {"stopped_epoch": 7}
    assert checkpoint_callback_state({}) == {}
