"""Fusion blocks (``FUSIONS``): where speed and command meet the image, and the auxiliary tasks the controls.

A fusion block implements the two joints of the paper's network (sec. 3.3) — see
:class:`mtlfd.models.fusion.base.Fusion` for the contract.
"""

from mtlfd.models.fusion import attention, concat, spatial
from mtlfd.models.fusion.base import Fusion

__all__ = ["Fusion", "attention", "concat", "spatial"]
