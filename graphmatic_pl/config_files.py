"""The bundled YAML configs (``configs/``): one per row of the paper's Table I, the defaults, the quickstart, and
the scales of the grid (``configs/scales/``), found by name from any working directory."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from graphmatic_pl.errors import UserInputError

__all__ = ["DEFAULTS", "config_folder", "bundled_configs", "bundled_config"]

#: Read first by every Lightning subcommand (trainer, logger, callbacks).
DEFAULTS = "defaults.yaml"


def config_folder() -> Path:
    """The bundled ``configs/`` folder: the repository's in a source checkout, else the installed copy."""
    return Path(str(resources.files("graphmatic_pl") / "configs"))


def bundled_configs() -> list[str]:
    """File names of the bundled run configs (``rg-n-3-2-32.yaml`` ...), without the defaults and the scales."""
    return sorted(p.name for p in config_folder().glob("*.yaml") if p.name != DEFAULTS)


def bundled_config(name: str) -> Path:
    """Resolve a ``--config`` value: an existing file stays as it is; otherwise a name (``rg-n-5``,
    ``rg-n-5.yaml``, ``scales/cpu-dof3.yaml``) is looked up in the bundled ``configs/``."""
    path = Path(name)
    if path.is_file():
        return path
    if not path.is_absolute() and ".." not in path.parts:
        for candidate in (name, f"{name}.yaml"):
            found = config_folder() / candidate
            if found.is_file():
                return found
    if path.parent == Path("."):
        raise UserInputError(f"unknown config '{name}': expected a YAML file or one of the bundled configs "
                             f"({', '.join(c[:-5] for c in bundled_configs())})")
    raise UserInputError(f"config file '{name}' does not exist")
