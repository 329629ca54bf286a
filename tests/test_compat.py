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


def test_the_data_batch_class_is_what_batch_builds_and_num_graphs_reads_the_private_count():
    # torch_geometric 2.8.1: Batch's metaclass builds one `DataBatch` class for Data; num_graphs reads
    # `_num_graphs` before it counts `ptr`.
    import torch
    from torch_geometric.data import Batch, Data

    from graphmatic_pl._compat import DataBatch, set_num_graphs

    built = Batch.from_data_list([Data(x=torch.zeros(2, 1)), Data(x=torch.zeros(3, 1))])
    assert type(built) is DataBatch and DataBatch.__name__ == "DataBatch"
    direct = type.__call__(DataBatch, x=torch.zeros(5, 1), ptr=torch.tensor([0, 2, 5]))
    set_num_graphs(direct, 7)  # a count that differs from ptr's, to show which one is read
    assert direct.num_graphs == 7


def test_the_cpu_probes_exist_and_answer():
    import torch

    from graphmatic_pl._compat import cpu_has_native_bf16

    assert callable(torch.cpu._is_avx512_bf16_supported) and callable(torch.cpu._is_amx_tile_supported)
    assert isinstance(cpu_has_native_bf16(), bool)


def test_jsonargparse_callables_are_partials_of_their_class():
    # jsonargparse 4.54: a class_path given for a callable type parses to a functools.partial naming the class.
    from collections.abc import Callable

    import torch
    from jsonargparse import ArgumentParser

    from graphmatic_pl._compat import callable_builds

    parser = ArgumentParser(exit_on_error=False)
    parser.add_argument("--scheduler", type=Callable[[torch.optim.Optimizer], torch.optim.lr_scheduler.LRScheduler])
    config = parser.parse_args(["--scheduler=torch.optim.lr_scheduler.OneCycleLR", "--scheduler.max_lr=0.1"])
    factory = parser.instantiate_classes(config).scheduler
    assert callable_builds(factory, torch.optim.lr_scheduler.OneCycleLR)
    assert not callable_builds(factory, torch.optim.lr_scheduler.StepLR)
