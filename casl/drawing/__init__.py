"""Drawing: the paper's figure, the floor's renderings and level surfaces."""

from casl._moved import submodules

__getattr__ = submodules(__name__)
