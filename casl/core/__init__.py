"""The core: errors, files, the kernel, barrier points, the models and the dynamics."""

from casl._moved import submodules

__getattr__ = submodules(__name__)
