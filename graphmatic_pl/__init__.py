"""graphmatic_pl: GraphMatic inverse kinematics of manipulator families with PyG and Lightning.

``graphmatic_pl.solve`` and ``graphmatic_pl.LearnedIK`` (:mod:`graphmatic_pl.ik`) are imported on first use, so
that importing a submodule (``graphmatic_pl.kinematics``) does not import the model and Lightning.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("graphmatic-pl")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__", "solve", "LearnedIK"]
_LAZY = ("solve", "LearnedIK")


def __getattr__(name: str):
    if name in _LAZY:
        from graphmatic_pl import ik

        return getattr(ik, name)
    raise AttributeError(f"module 'graphmatic_pl' has no attribute '{name}'")
