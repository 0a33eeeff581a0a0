"""The one error hierarchy of kinbot. Lower-layer exceptions (zenoh, msgpack, fastjsonschema,
yaml) are mapped to these at the boundary of `common/`; nothing else escapes it.

    KinbotError
    ├── MessageError (also ValueError)   a payload that cannot be accepted
    │   ├── CodecError                    not valid msgpack / array encoding / over the limits
    │   └── ValidationError               does not match its schema (has `.reason`)
    ├── ConfigError (also ValueError)    a bad config file, block, key or value
    └── BusError                          the transport failed (session, declare, put, get)
"""

from __future__ import annotations


class KinbotError(Exception):
    pass


class MessageError(KinbotError, ValueError):
    reason = "message"


class CodecError(MessageError):
    reason = "codec"


class ValidationError(MessageError):
    def __init__(self, message: str, reason: str = "schema") -> None:
        super().__init__(message)
        self.reason = reason


class ConfigError(KinbotError, ValueError):
    pass


class BusError(KinbotError):
    pass
