"""MCAP driver: DepthFrames from the depth channel of a recording.

The recording is read with `common.recording.iter_recording`: its later parts (`X.1.mcap`, ...)
too, and a part whose writer did not finish up to its last complete chunk (logged once).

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

from common.messages import DepthFrame
from common.recording import RecordingError, iter_recording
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
        try:
            for rec in iter_recording(self.path):
                if not self._wanted(rec.key):
                    continue
                found = True
                where = f"{self.path}: channel {rec.key} at log_time {rec.log_time_ns}"
                try:
                    frame = self.decode(rec.payload)
                except Exception as e:  # a decoder may raise anything; say where
                    raise DriverError(f"{where}: cannot decode message: {e}") from e
                yield check_frame(frame, where)
        except RecordingError as e:
            raise DriverError(f"{self.path}: not a readable MCAP file: {e}") from e
        if not found:
            want = self.topic or f"*{self.topic_suffix}"
            raise DriverError(f"{self.path}: no messages on a depth channel ({want})")
