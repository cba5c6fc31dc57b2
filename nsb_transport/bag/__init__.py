"""Recording layer of a run: the project's message types and rosbag2 MCAP writing and reading,
ROS-free (rosbags does the CDR).

``RunBagWriter`` writes a run's topics from plain arrays; ``read_run`` reads them back as numpy
arrays per topic. Errors are ``BagError`` subclasses.
"""

from nsb_transport.bag.reader import (
    BagNotFoundError,
    CorruptBagError,
    OldBagLayoutError,
    RunBag,
    Scan,
    TopicNotFoundError,
    TopicSeries,
    decode_scan,
    read_run,
)
from nsb_transport.bag.types import (
    BagError,
    MsgDefinitionError,
    default_typestore,
    find_msg_dir,
    make_typestore,
)
from nsb_transport.bag.writer import BagExistsError, RunBagWriter

__all__ = [
    "BagError",
    "BagExistsError",
    "BagNotFoundError",
    "CorruptBagError",
    "MsgDefinitionError",
    "OldBagLayoutError",
    "RunBag",
    "RunBagWriter",
    "Scan",
    "TopicNotFoundError",
    "TopicSeries",
    "decode_scan",
    "default_typestore",
    "find_msg_dir",
    "make_typestore",
    "read_run",
]
