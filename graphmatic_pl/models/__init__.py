"""Graph neural network models for GraphMatic."""

from graphmatic_pl.models.conv import GraphMaticConv

__all__ = ["GraphMaticConv"]
