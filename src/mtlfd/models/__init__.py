"""The MT-LfD network and its registered parts (encoders, fusion blocks, heads). Never imports highway-env.

Importing this package registers the built-in encoders, fusion blocks and heads.
"""

from mtlfd.models import encoders, fusion, heads
from mtlfd.models.mtlfd import MTLfDNet, build_network, count_parameters

__all__ = ["MTLfDNet", "build_network", "count_parameters", "encoders", "fusion", "heads"]
