"""Fixtures shared by the test modules: tiny datasets of every bundled family, resolved bundled configs."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import yaml

from graphmatic_pl.data.generate import GenerationSpec, generate_dataset
from graphmatic_pl.kinematics import load_family

_RESOLVED: dict[str, dict] = {}


def resolved_config(name: str, capsys=None) -> dict:
    """The whole config of a bundled config name as ``fit --print_config`` resolves it (cached)."""
    if name not in _RESOLVED:
        import contextlib
        import io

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
    """A tiny dataset of each bundled family: 3 configurations x 40 samples, 20 validation samples."""
    root = tmp_path_factory.mktemp("families")
    return {name: generate_dataset(GenerationSpec(load_family(name), samples_per_config=40, configs=3,
                                                  validation_samples=20, validation_configs=2, seed=1),
                                   root, progress=False)
            for name in ("dof3", "dof5", "dof6")}
