"""Data: the worlds, the demonstrations, their importers and their rewards."""

from casl._moved import submodules

__getattr__ = submodules(__name__)
