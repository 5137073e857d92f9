"""Simulation: the simulated wheelchair, scripted drivers and the paper's scenario."""

from casl._moved import submodules

__getattr__ = submodules(__name__)
