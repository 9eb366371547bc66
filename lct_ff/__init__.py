"""lct_ff: feed-forward compensation of body-pointing uncertainties for laser terminals.

Layers (see docs/architecture.md): ``core`` and ``sim`` are pure numpy/scipy and never import
ROS; ``nodes`` are thin rclpy wrappers; ``cli`` drives offline work.
"""
from lct_ff.errors import LctFfError

__all__ = ['LctFfError']
__version__ = '0.1.0'
