"""MCAP bags in the rosbag2 ``ros2`` profile: writing, reading, recovery (no ROS import).

- :mod:`lct_ff.bag.msgdef` -- ``ros2msg`` schema text exactly as rosbag2 builds it.
- :mod:`lct_ff.bag.qos` -- offered QoS profiles as rosbag2 v9 stores them.
- :mod:`lct_ff.bag.writer` -- :class:`BagWriter` (chunked, zstd/lz4, split, ``metadata.yaml``).
- :mod:`lct_ff.bag.reader` -- :func:`iter_raw`, :func:`iter_decoded`, :func:`bag_info`,
  :func:`recover`.
"""
import importlib

#: what the package re-exports, and from which module; loaded on first use (PEP 562), so that
#: importing one light module (``lct_ff.bag.msgdef``, ``lct_ff.bag.qos``) does not load the
#: MCAP reader and writer with their compression libraries
_EXPORTS = {'BagInfo': 'reader', 'RawMessage': 'reader', 'RecoveryReport': 'reader',
            'bag_files': 'reader', 'bag_info': 'reader', 'iter_decoded': 'reader',
            'iter_raw': 'reader', 'recover': 'reader', 'BagWriter': 'writer',
            'BagWriterSettings': 'writer', 'TopicInfo': 'writer'}


def __getattr__(name):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f'lct_ff.bag.{_EXPORTS[name]}'), name)
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')


__all__ = ['BagInfo', 'BagWriter', 'BagWriterSettings', 'RawMessage', 'RecoveryReport',
           'TopicInfo', 'bag_files', 'bag_info', 'iter_decoded', 'iter_raw', 'recover']
