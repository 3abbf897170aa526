#!/usr/bin/env python3
"""Reads MCAP files with the Python `mcap` and `rosbags` packages; prints JSON.

Usage: python python_readers.py full FILE...   (make_reader + rosbags AnyReader)
       python python_readers.py scan FILE...   (NonSeekingReader; a truncated
                                                file's complete chunks)

Used by mcap-record's tests as an independent reader.
"""

import json
import sys
from pathlib import Path

from mcap.reader import NonSeekingReader, make_reader


def read_mcap(path, scan):
    out = {'messages': {}, 'schemas': {}, 'sequences': {}, 'metadata': [], 'error': None}
    with open(path, 'rb') as f:
        reader = NonSeekingReader(f, validate_crcs=True) if scan else make_reader(f)
        try:
            if not scan:  # a non-seeking reader allows one query only
                out['profile'] = reader.get_header().profile
            # log_time_order=False: stream in file order (sorting would read
            # everything first, and a truncated file would yield nothing).
            for schema, channel, message in reader.iter_messages(log_time_order=not scan):
                out['messages'][channel.topic] = out['messages'].get(channel.topic, 0) + 1
                out['schemas'][channel.topic] = [schema.name, schema.encoding,
                                                 channel.message_encoding]
                out['sequences'].setdefault(channel.topic, []).append(message.sequence)
            if not scan:
                out['metadata'] = [
                    {'name': m.name, 'metadata': dict(m.metadata)} for m in reader.iter_metadata()
                ]
        except Exception as e:  # a truncated file ends in an error: report it
            out['error'] = f'{type(e).__name__}: {e}'
    return out


def read_rosbags(path):
    from rosbags.highlevel import AnyReader
    out = {'topics': {}, 'clouds': []}
    with AnyReader([Path(path)]) as reader:
        for conn in reader.connections:
            out['topics'][conn.topic] = [conn.msgtype, conn.msgcount]
        for conn, _t, raw in reader.messages():
            if conn.msgtype == 'sensor_msgs/msg/PointCloud2' and len(out['clouds']) < 2:
                msg = reader.deserialize(raw, conn.msgtype)
                out['clouds'].append({
                    'frame_id': msg.header.frame_id,
                    'width': msg.width,
                    'point_step': msg.point_step,
                    'fields': [[f.name, f.offset, f.datatype] for f in msg.fields],
                    'data_len': len(msg.data),
                    'first_bytes': [int(b) for b in msg.data[:24]],
                })
    return out


def main():
    mode, files = sys.argv[1], sys.argv[2:]
    result = {}
    for path in files:
        entry = read_mcap(path, scan=(mode == 'scan'))
        if mode == 'full':
            entry['rosbags'] = read_rosbags(path)
        result[path] = entry
    json.dump(result, sys.stdout)


if __name__ == '__main__':
    main()
