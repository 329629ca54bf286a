"""graphmatic_pl: GraphMatic inverse kinematics of manipulator families with PyG and Lightning."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("graphmatic-pl")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
