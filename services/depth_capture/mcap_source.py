"""MCAP driver: DepthFrames from the depth channel of a recording.

Messages on the channel are msgpack maps. numpy arrays inside them use an ext type owned by the
project codec, so decoding is a parameter: `decode(bytes) -> dict` (pass the codec's decoder).
The default, plain `msgpack.unpackb`, only works for recordings without ext types and is
rejected with a clear error when `depth_mm` comes back undecoded.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import msgpack
from mcap.exceptions import McapError
from mcap.reader import make_reader

from common.messages import DepthFrame
from services.depth_capture.drivers import DepthDriver, DriverError, check_frame

Decode = Callable[[bytes], dict[str, Any]]


def plain_msgpack(data: bytes) -> dict[str, Any]:
    out: dict[str, Any] = msgpack.unpackb(data, raw=False)
    return out


class McapDriver(DepthDriver):
    """Yields the frames of every channel whose topic ends with `topic_suffix` (or equals
    `topic`), in log-time order."""

    name = "mcap"

    def __init__(
        self,
        path: str | os.PathLike[str],
        decode: Decode = plain_msgpack,
        topic: str | None = None,
        topic_suffix: str = "/depth",
    ) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise DriverError(f"{self.path}: no such recording")
        self.decode = decode
        self.topic = topic
        self.topic_suffix = topic_suffix

    def _wanted(self, topic: str) -> bool:
        return topic == self.topic if self.topic is not None else topic.endswith(self.topic_suffix)

    def frames(self) -> Iterator[DepthFrame]:
        found = False
        with open(self.path, "rb") as f:
            try:
                reader = make_reader(f)
                for _schema, channel, message in reader.iter_messages():
                    if not self._wanted(channel.topic):
                        continue
                    found = True
                    where = f"{self.path}: channel {channel.topic} at log_time {message.log_time}"
                    try:
                        frame = self.decode(message.data)
                    except Exception as e:  # a decoder may raise anything; say where
                        raise DriverError(f"{where}: cannot decode message: {e}") from e
                    yield check_frame(frame, where)
            except McapError as e:
                raise DriverError(f"{self.path}: not a readable MCAP file: {e}") from e
        if not found:
            want = self.topic or f"*{self.topic_suffix}"
            raise DriverError(f"{self.path}: no messages on a depth channel ({want})")
