"""Active learning: how unsure h is, and what to drive or compare next."""

from casl._moved import submodules

__getattr__ = submodules(__name__)
