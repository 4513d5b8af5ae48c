"""Batched matrix Lie groups SO(2), SE(2), SO(3), SE(3) for numpy arrays and torch tensors.

``from logogeo.lie import SO2, SE2, SO3, SE3``. See :mod:`logogeo.lie._base` for the design
(one parameter array per value, component-first storage, kernels shared by SE2 and SE3) and
docs/api_contract.md for the public names. Importing this module does not import torch.
"""

from logogeo.lie._base import LieGroup, SEBase, SOBase
from logogeo.lie.se2 import SE2
from logogeo.lie.se3 import SE3
from logogeo.lie.so2 import SO2
from logogeo.lie.so3 import SO3

__all__ = ["SO2", "SE2", "SO3", "SE3", "LieGroup", "SOBase", "SEBase"]
