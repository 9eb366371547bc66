"""MCAP bags in the rosbag2 ``ros2`` profile: writing, reading, recovery (no ROS import).

- :mod:`lct_ff.bag.msgdef` -- ``ros2msg`` schema text exactly as rosbag2 builds it.
- :mod:`lct_ff.bag.qos` -- offered QoS profiles as rosbag2 v9 stores them.
- :mod:`lct_ff.bag.writer` -- :class:`BagWriter` (chunked, zstd/lz4, split, ``metadata.yaml``).
- :mod:`lct_ff.bag.reader` -- :func:`iter_raw`, :func:`iter_decoded`, :func:`bag_info`,
  :func:`recover`.
"""
from lct_ff.bag.reader import (
    BagInfo,
    RawMessage,
    RecoveryReport,
    bag_files,
    bag_info,
    iter_decoded,
    iter_raw,
    recover,
)
from lct_ff.bag.writer import BagWriter, BagWriterSettings, TopicInfo

__all__ = ['BagInfo', 'BagWriter', 'BagWriterSettings', 'RawMessage', 'RecoveryReport',
           'TopicInfo', 'bag_files', 'bag_info', 'iter_decoded', 'iter_raw', 'recover']
