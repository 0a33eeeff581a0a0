"""Decoding Foxglove protobuf messages from the schema that travels with them (no app)."""

from __future__ import annotations

from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, json_format, message_factory


def decode(schema_name: str, schema_data: bytes, payload: bytes) -> dict[str, Any]:
    """`payload` as a dict (protobuf JSON names, defaults included), using the
    FileDescriptorSet `schema_data` an MCAP schema record or a WebSocket advertise carries."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema_data)
    pool = descriptor_pool.DescriptorPool()
    for fd in fds.file:  # dependencies come first in the set
        pool.Add(fd)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))
    return json_format.MessageToDict(
        cls.FromString(payload), always_print_fields_with_no_presence=True
    )


def decode_message(fmsg: Any) -> dict[str, Any]:
    """A Foxglove SDK message object, encoded then decoded back through its own schema."""
    s = fmsg.get_schema()
    return decode(s.name, s.data, fmsg.encode())
