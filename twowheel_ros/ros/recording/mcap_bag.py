"""
Write ROS 2 bags in the MCAP format that rosbag2 and Foxglove read.

rosbag2 is not installable here, so the report records through the `mcap` library:
messages are stored exactly as they crossed DDS (CDR bytes from raw subscriptions)
under `ros2msg` schemas assembled from the installed `.msg` files, the layout
`ros2 bag record -s mcap` produces.
"""

import os
import re
import sys

from mcap.writer import Writer

_BUILTIN_TYPES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring',
))
_SEPARATOR = '=' * 80


def _share_dirs():
    """Yield the share/ directories to search for interface files, ament index first."""
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            yield os.path.join(prefix, 'share')
    yield os.path.join(sys.prefix, 'share')


def _msg_file(package, name):
    for share in _share_dirs():
        candidate = os.path.join(share, package, 'msg', name + '.msg')
        if os.path.isfile(candidate):
            return candidate
    raise LookupError(f'no interface file for {package}/msg/{name} under '
                      f'{", ".join(_share_dirs())}')


def _field_types(text, package):
    """Return the non-builtin types named by the fields of a .msg text as pkg/Name."""
    found = []
    for raw in text.splitlines():
        line = raw.split('#', 1)[0].strip()
        if not line:
            continue
        # Constants (TYPE NAME=VALUE) always have builtin types, so the type check
        # below is enough to skip them.
        parts = line.split()
        base = re.sub(r'\[.*\]$', '', parts[0])
        base = re.sub(r'<=\d+$', '', base)
        if base in _BUILTIN_TYPES:
            continue
        if base == 'Header':
            base = 'std_msgs/Header'
        if '/' not in base:
            base = f'{package}/{base}'
        found.append(base.replace('/msg/', '/'))
    return found


def message_definition_text(type_name):
    """Return the full ros2msg definition of `pkg/msg/Name` with its dependencies."""
    package, _, name = type_name.partition('/msg/')
    if not name:
        raise ValueError(f'type name must look like pkg/msg/Name, got {type_name!r}')
    with open(_msg_file(package, name), 'r', encoding='utf-8') as stream:
        main_text = stream.read()
    parts = [main_text.rstrip('\n')]
    seen = set()
    pending = _field_types(main_text, package)
    while pending:
        dep = pending.pop(0)
        if dep in seen:
            continue
        seen.add(dep)
        dep_package, dep_name = dep.split('/')
        with open(_msg_file(dep_package, dep_name), 'r', encoding='utf-8') as stream:
            dep_text = stream.read()
        parts.append(f'{_SEPARATOR}\nMSG: {dep}\n{dep_text.rstrip()}')
        pending.extend(_field_types(dep_text, dep_package))
    return '\n'.join(parts) + '\n'


class McapBag:
    """An MCAP file of CDR-serialised ROS 2 messages, one channel per topic."""

    def __init__(self, path):
        """Open `path` for writing (the parent directory must exist)."""
        self.path = path
        self._stream = open(path, 'wb')
        self._writer = Writer(self._stream)
        self._writer.start(profile='ros2', library='twowheel_ros')
        self._schemas = {}
        self._channels = {}
        self._sequence = 0
        self.message_count = 0

    def add_topic(self, topic, type_name):
        """Register a topic of ROS type `pkg/msg/Name` before its first message."""
        if topic in self._channels:
            return
        if type_name not in self._schemas:
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding='ros2msg',
                data=message_definition_text(type_name).encode())
        self._channels[topic] = self._writer.register_channel(
            topic=topic, message_encoding='cdr', schema_id=self._schemas[type_name])

    def write(self, topic, cdr_bytes, log_time_ns, publish_time_ns=None):
        """Append one serialised message on a registered topic."""
        self._sequence += 1
        self._writer.add_message(
            channel_id=self._channels[topic], log_time=int(log_time_ns),
            data=bytes(cdr_bytes), sequence=self._sequence,
            publish_time=int(log_time_ns if publish_time_ns is None else publish_time_ns))
        self.message_count += 1

    def close(self):
        """Finish the file (summary and index records) and close it."""
        if self._stream is not None:
            self._writer.finish()
            self._stream.close()
            self._stream = None
