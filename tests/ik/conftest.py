"""Two tiny fits (RG and DE, 3 DOF) whose checkpoints the solver's tests load."""

import contextlib
import io
import sys
from pathlib import Path

import pytest

from graphmatic_pl.cli.trainer import cli_main


def tiny_fit(tmp: Path, *extra: str) -> Path:
    """A two-epoch quickstart fit on 3 x 300 samples; returns its run folder."""
    args = ["fit", "--config", "quickstart", f"--data.root={tmp / 'data'}", "--data.samples_per_config=300",
            "--data.configs=3", "--data.validation_samples=60", "--data.validation_configs=2",
            "--data.batch_size=128", "--trainer.max_epochs=2", "--model.schedule_epochs=2", "--test_after_fit=false",
            f"--trainer.logger.init_args.save_dir={tmp / 'runs'}", "--trainer.enable_progress_bar=false",
            "--trainer.enable_model_summary=false", "--trainer.log_every_n_steps=1", *extra]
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
