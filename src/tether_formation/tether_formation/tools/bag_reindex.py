"""Recover a bag whose recorder was killed before it could close it.

A recorder that gets SIGKILL (or loses power) leaves an MCAP file without its summary and
no ``metadata.yaml``, which rosbag2 readers refuse. This tool reads the file record by
record up to where it breaks off and writes the messages into a complete bag in the same
directory; the original file is kept as ``<name>.mcap.broken``. What was still in the
recorder's unwritten chunk is lost; the tool says how many messages it recovered.

``python -m tether_formation.tools.bag_reindex BAG_DIR``; exit status 0 when the bag is
complete (recovered or already fine), 1 when there was nothing to recover.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile

from mcap.exceptions import McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
import yaml

from ..records.bag_file import BagTopic, BagWriter

_METADATA = 'metadata.yaml'


def _topic(channel: Channel, schemas: dict[int, Schema]) -> BagTopic:
    profiles = yaml.safe_load(channel.metadata.get('offered_qos_profiles', '') or '[]') or [{}]
    qos = profiles[0]
    return BagTopic(channel.topic, schemas[channel.schema_id].name,
                    reliable=qos.get('reliability', 'reliable') == 'reliable',
                    transient_local=qos.get('durability', 'volatile') == 'transient_local',
                    depth=int(qos.get('depth', 10)))


def read_until_broken(path: str) -> tuple[list[BagTopic], list[tuple[str, int, bytes]], str]:
    """Return the topics and messages readable from an MCAP file, and where it stopped.

    The last element is '' when the file ended cleanly, else the reason reading stopped.
    """
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    messages: list[tuple[str, int, bytes]] = []
    stopped = ''
    with open(path, 'rb') as f:
        try:
            for record in StreamReader(f).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message) and record.channel_id in channels:
                    messages.append((channels[record.channel_id].topic, record.log_time,
                                     record.data))
        except (McapError, EOFError, ValueError, OSError) as exc:
            stopped = f'{type(exc).__name__}: {exc}'.rstrip(': ')
    topics = [_topic(c, schemas) for c in channels.values() if c.schema_id in schemas]
    return topics, messages, stopped


def reindex(bag_dir: str) -> tuple[dict[str, int], str]:
    """Rewrite the bag in ``bag_dir`` from what its MCAP file holds.

    Returns the message count per topic and where reading the old file stopped (as
    :func:`read_until_broken`).

    Raises
    ------
    FileNotFoundError
        If the directory holds no MCAP file.
    """
    names = sorted(n for n in os.listdir(bag_dir) if n.endswith('.mcap'))
    if not names:
        raise FileNotFoundError(f'no .mcap file in {bag_dir}')
    source = os.path.join(bag_dir, names[0])
    topics, messages, stopped = read_until_broken(source)
    scratch = tempfile.mkdtemp(dir=os.path.dirname(os.path.abspath(bag_dir)))
    new_bag = os.path.join(scratch, os.path.basename(os.path.abspath(bag_dir)))
    writer = BagWriter(new_bag, topics)
    for topic, stamp_ns, data in sorted(messages, key=lambda m: m[1]):
        writer.write(topic, stamp_ns, data)
    writer.close()
    os.replace(source, source + '.broken')
    for name in os.listdir(new_bag):
        os.replace(os.path.join(new_bag, name), os.path.join(bag_dir, name))
    shutil.rmtree(scratch)
    return dict(writer.counts), stopped


def main(argv: list[str] | None = None) -> int:
    """Command line: recover the bag directory given."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('bag', help='bag directory (with the .mcap file)')
    options = parser.parse_args(argv)
    if os.path.exists(os.path.join(options.bag, _METADATA)):
        print(f'[bag_reindex] {options.bag} is complete ({_METADATA} present)')
        return 0
    try:
        counts, stopped = reindex(options.bag)
    except FileNotFoundError as exc:
        print(f'[bag_reindex] {exc}', file=sys.stderr)
        return 1
    total = sum(counts.values())
    print(f'[bag_reindex] recovered {total} messages into {options.bag}: '
          + ', '.join(f'{k} {v}' for k, v in counts.items())
          + (f'; the old file broke off ({stopped})' if stopped else ''))
    return 0 if total else 1


if __name__ == '__main__':
    sys.exit(main())
