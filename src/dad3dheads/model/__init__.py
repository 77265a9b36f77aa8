"""DAD-3DNet: the network, its parameter spec and the head-model decoding."""

from .dad3dnet import DAD3DNet, DAD3DNetOutput, decode
from .spec import HeadParams, ParameterSpec

__all__ = ["DAD3DNet", "DAD3DNetOutput", "HeadParams", "ParameterSpec", "decode"]
