"""Assessment: evaluation, metrics, shared control and the verification of the assist."""

from casl._moved import submodules

__getattr__ = submodules(__name__)
