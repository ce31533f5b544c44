"""rosbag2 bags with MCAP storage, read and written without rosbag2 (not on PyPI).

A bag is a directory holding `metadata.yaml` (rosbag2 metadata version 8, which both
Humble and Jazzy parse) and one or more `.mcap` files (profile ros2, schema encoding
ros2msg with the full dependent definitions, message encoding cdr). Messages stay
serialized bytes throughout: recording and playing never deserialise them.
"""
from weed_bag.errors import BagError
from weed_bag.metadata import BagMetadata, FileInfo, read_metadata, TopicInfo
from weed_bag.reader import BagMessage, BagReader
from weed_bag.writer import BagWriter

__all__ = [
    'BagError',
    'BagMessage',
    'BagMetadata',
    'BagReader',
    'BagWriter',
    'FileInfo',
    'TopicInfo',
    'read_metadata',
]
