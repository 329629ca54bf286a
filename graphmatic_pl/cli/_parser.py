"""The argparse parser of the argparse subcommands (``generate``, ``analyze``, ``reproduce``)."""

from __future__ import annotations

import argparse

__all__ = ["OneLineParser"]


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line (exit code 2), as every error a user can cause is."""

    def error(self, message: str) -> None:  # argparse prints the whole usage block; one line is enough
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")
