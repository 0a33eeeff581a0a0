"""Typed publish / subscribe / query over zenoh, and an in-memory bus with the same interface.

Every message is a dict validated against a schema from `schemas/` (by name) and packed with
`common.codec`. Incoming payloads that fail to decode or validate are counted per reason, logged
once per (key, reason), and dropped; the subscriber keeps running. The schemas bound every value
(coordinates, sizes, stamps); on top of them a stamp more than `STAMP_AHEAD_MAX_S` ahead of this
machine's clock is refused (`stamp_ahead`): it would make every later message look old. Exceptions
raised by user callbacks are counted as errors (by where and kind) and logged once per kind,
never propagated into the transport.

Code names a message's type, a TypedDict of `common.messages`: a subscriber's callback declares
the message it takes, a `Publisher[PoseEstimate]` takes only PoseEstimates. Validation against
the schema is what makes a received dict that type.

A `Transport` is the one small boundary: raw bytes in and out. `ZenohTransport` maps zenoh's
errors to `BusError`; `MemoryTransport` dispatches in-process for unit tests.
"""

from __future__ import annotations

import argparse
import logging
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Generic, Protocol, TypeVar, cast

import zenoh

from common import codec, schemas
from common.errors import BusError, MessageError, ValidationError
from common.zenohconf import DEFAULT_CONFIG, Endpoints, zenoh_config
from common.zenohconf import DEPLOY_ZENOH as DEPLOY_ZENOH

log = logging.getLogger("kinbot.bus")

STAMP_AHEAD_MAX_S = 24 * 3600.0  # clocks of robot and PC may differ, not by a day

RawCallback = Callable[[str, bytes], None]
# a queryable handler gets (key, payload or None, selector parameters) and returns replies
RawQueryHandler = Callable[[str, bytes | None, dict[str, str]], list[tuple[str, bytes]]]

# a message type: a TypedDict of common.messages (or a plain dict where any message will do)
M = TypeVar("M", bound=Mapping[str, Any])
# a query's request: None when the query carries none
Q = TypeVar("Q", bound=Mapping[str, Any] | None)


@dataclass
class RawReply:
    key: str
    payload: bytes
    ok: bool


class Transport(Protocol):
    def put(self, key: str, payload: bytes, express: bool = True) -> None: ...
    def subscribe(self, key: str, cb: RawCallback) -> Any: ...
    def queryable(self, key: str, handler: RawQueryHandler) -> Any: ...
    def get(self, selector: str, payload: bytes | None, timeout_s: float) -> list[RawReply]: ...
    def token(self, key: str) -> Any: ...
    def alive(self, key: str, timeout_s: float) -> list[str]: ...
    def watch_alive(self, key: str, cb: Callable[[str, bool], None]) -> Any: ...
    def undeclare(self, handle: Any) -> None: ...
    def matched(self, keys: list[str], timeout_s: float) -> bool: ...
    def close(self) -> None: ...


# ---------------------------------------------------------------- counters


@dataclass
class Counters:
    messages_in: int = 0
    messages_out: int = 0
    rejected: int = 0
    errors: int = 0
    rejected_by_reason: dict[str, int] = field(default_factory=dict)
    errors_by_kind: dict[str, int] = field(default_factory=dict)  # "<where>: <exception type>"
    last_latency_ms: float = 0.0
    _logged: set[tuple[str, str]] = field(default_factory=set, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def got(self, stamp_ns: Any) -> None:
        with self._lock:
            self.messages_in += 1
            if isinstance(stamp_ns, int) and stamp_ns > 0:
                latency_ms = (time.time_ns() - stamp_ns) / 1e6
                if abs(latency_ms) < STAMP_AHEAD_MAX_S * 1e3:  # not a replayed or made-up stamp
                    self.last_latency_ms = latency_ms

    def sent(self) -> None:
        with self._lock:
            self.messages_out += 1

    def reject(self, key: str, err: MessageError) -> None:
        reason = getattr(err, "reason", "message")
        with self._lock:
            self.rejected += 1
            self.rejected_by_reason[reason] = self.rejected_by_reason.get(reason, 0) + 1
            first = (key, reason) not in self._logged
            self._logged.add((key, reason))
        if first:
            log.warning("dropped bad message on %s (%s): %s", key, reason, err)

    def error(self, where: str, exc: BaseException) -> None:
        """An exception while handling one message: counted by kind, logged once per kind."""
        kind = f"{where}: {type(exc).__name__}"
        with self._lock:
            self.errors += 1
            self.errors_by_kind[kind] = self.errors_by_kind.get(kind, 0) + 1
            first = (where, type(exc).__name__) not in self._logged
            self._logged.add((where, type(exc).__name__))
        if first:
            log.error("error in %s: %r", where, exc, exc_info=exc)

    def snapshot(self) -> dict[str, Any]:
        with self._lock:
            return {
                "messages_in": self.messages_in,
                "messages_out": self.messages_out,
                "rejected": self.rejected,
                "errors": self.errors,
                "rejected_by_reason": dict(self.rejected_by_reason),
                "errors_by_kind": dict(self.errors_by_kind),
                "last_latency_ms": self.last_latency_ms,
            }


# ---------------------------------------------------------------- typed bus


@dataclass
class Reply(Generic[M]):
    key: str
    msg: M | None
    error: str | None = None


def _encode(msg: Mapping[str, Any]) -> bytes:
    # a TypedDict is a dict at runtime, which mypy sees only as a Mapping
    return codec.encode(cast(dict[str, Any], msg))


class Publisher(Generic[M]):
    """Publishes messages of one schema; annotate it `Publisher[<its TypedDict>]`."""

    def __init__(self, bus: Bus, key: str, schema: str, express: bool) -> None:
        self.key = key
        self._bus = bus
        self.schema = schemas.get(schema)
        self._express = express

    def put(self, msg: M, validated: bool = False) -> None:
        """Validate (a bug here is ours: raises ValidationError; `validated`: the caller already
        did, with `self.schema`) and publish."""
        if not validated:
            self.schema.validate(msg)
        self._bus.transport.put(self.key, _encode(msg), self._express)
        self._bus.counters.sent()


class Bus:
    """Typed helpers over a Transport. `robot` scopes the `kinbot/<robot>/...` keys."""

    def __init__(self, transport: Transport, robot: str = "r1") -> None:
        self.transport = transport
        self.robot = robot
        self.counters = Counters()
        self._handles: list[Any] = []

    def key(self, suffix: str) -> str:
        """`kinbot/<robot>/<suffix>`."""
        return f"kinbot/{self.robot}/{suffix}"

    def publisher(self, key: str, schema: str, express: bool = False) -> Publisher[Any]:
        """`express`: sent at once, never batched with others (the commands that stop wheels);
        a stream batches what leaves together (a frame's depth and scan), one wake-up of the
        router and of each subscriber for several samples."""
        return Publisher(self, key, schema, express)

    def publish(self, key: str, schema: str, msg: Mapping[str, Any]) -> None:
        Publisher[Mapping[str, Any]](self, key, schema, True).put(msg)

    def decode(self, key: str, payload: bytes, schema: schemas.Schema) -> dict[str, Any] | None:
        """Decode + validate, or count the rejection and return None."""
        try:
            msg = schema.validate(codec.decode(payload))
            _check_stamp(msg, schema.name)
        except MessageError as e:
            self.counters.reject(key, e)
            return None
        return msg

    def subscribe(self, key: str, schema: str, callback: Callable[[M, str], None]) -> Any:
        """Call `callback(msg, key)` for every valid message; bad ones are counted and dropped.

        `callback` declares the message type it takes (the TypedDict named as `schema`)."""
        sch = schemas.get(schema)

        def on_raw(k: str, payload: bytes) -> None:
            msg = self.decode(k, payload, sch)
            if msg is None:
                return
            self.counters.got(msg.get("stamp_ns"))
            try:
                callback(cast(M, msg), k)  # valid against the schema: a message of its type
            except Exception as e:  # noqa: BLE001 - a callback bug must not kill the transport
                self.counters.error(f"subscriber {key}", e)

        h = self.transport.subscribe(key, on_raw)
        self._handles.append(h)
        return h

    def subscribe_raw(self, key: str, callback: RawCallback) -> Any:
        h = self.transport.subscribe(key, callback)
        self._handles.append(h)
        return h

    def undeclare(self, handle: Any) -> None:
        """End a subscription or queryable this bus declared (what `subscribe_raw`, `subscribe`
        or `queryable` returned): nothing more is delivered to it."""
        if handle in self._handles:
            self._handles.remove(handle)
        self.transport.undeclare(handle)

    def queryable(
        self,
        key: str,
        reply_schema: str,
        handler: Callable[[Q, str, dict[str, str]], M | None],
        request_schema: str | None = None,
    ) -> Any:
        """Answer queries on `key` with `handler(request or None, key, params) -> reply`.

        A request that fails its schema is answered with an error reply naming the reason.
        Returning None sends no reply.
        """
        rep = schemas.get(reply_schema)
        req = schemas.get(request_schema) if request_schema else None

        def on_query(
            k: str, payload: bytes | None, params: dict[str, str]
        ) -> list[tuple[str, bytes]]:
            request = None
            if req is not None and payload:
                request = self.decode(k, payload, req)
                if request is None:
                    raise MessageError(f"request does not match {req.name}")
            elif req is not None:
                request = req.validate({})
            self.counters.got(None)
            try:
                out = handler(cast(Q, request), k, params)  # valid, as in subscribe
            except MessageError:
                raise
            except Exception as e:
                self.counters.error(f"queryable {key}", e)
                raise
            if out is None:
                return []
            rep.validate(out)
            self.counters.sent()
            return [(key, _encode(out))]

        h = self.transport.queryable(key, on_query)
        self._handles.append(h)
        return h

    def get(
        self,
        selector: str,
        reply_schema: str,
        request: Mapping[str, Any] | None = None,
        request_schema: str | None = None,
        timeout_s: float = 2.0,
    ) -> list[Reply[Any]]:
        """Query and return every reply, decoded; bad or error replies carry `error`.

        Annotate the result `list[Reply[<the TypedDict named as reply_schema>]]`."""
        payload = None
        if request is not None:
            if request_schema:
                schemas.get(request_schema).validate(request)
            payload = _encode(request)
        rep = schemas.get(reply_schema)
        out: list[Reply[Any]] = []
        for r in self.transport.get(selector, payload, timeout_s):
            if not r.ok:
                out.append(Reply(r.key, None, r.payload.decode(errors="replace")))
                continue
            msg = self.decode(r.key, r.payload, rep)
            out.append(Reply(r.key, msg, None if msg is not None else "invalid reply"))
        return out

    def token(self, key: str) -> Any:
        return self.transport.token(key)

    def alive(self, key: str, timeout_s: float = 1.0) -> list[str]:
        return self.transport.alive(key, timeout_s)

    def watch_alive(self, key: str, cb: Callable[[str, bool], None]) -> Any:
        """`cb(token_key, alive)` when a liveliness token matching `key` appears (True, also for
        those already there) or goes (False: undeclared, or its process died)."""
        return self.transport.watch_alive(key, cb)

    def close(self) -> None:
        self.transport.close()


def _check_stamp(msg: dict[str, Any], schema: str) -> None:
    stamp = msg.get("stamp_ns")
    if isinstance(stamp, int) and stamp > time.time_ns() + STAMP_AHEAD_MAX_S * 1e9:
        ahead_h = (stamp - time.time_ns()) / 3.6e12
        raise ValidationError(
            f"{schema}: stamp_ns {stamp} is {ahead_h:.0f} h ahead of this machine's clock",
            "stamp_ahead",
        )


# ---------------------------------------------------------------- zenoh


_BLOCK = zenoh.CongestionControl.BLOCK


class ZenohTransport:
    def __init__(self, conf: zenoh.Config) -> None:
        try:
            self.session = zenoh.open(conf)
        except zenoh.ZError as e:
            raise BusError(f"cannot open zenoh session: {e}") from None
        self._closed = False

    def put(self, key: str, payload: bytes, express: bool = True) -> None:
        try:
            # BLOCK: a congested link slows the publisher instead of silently losing samples
            # (the recorder must see everything); express: never batched
            self.session.put(key, payload, express=express, congestion_control=_BLOCK)
        except zenoh.ZError as e:
            raise BusError(f"put on {key} failed: {e}") from None

    def matched(self, keys: list[str], timeout_s: float) -> bool:
        """Wait until this session knows a subscriber of each of `keys` (a fresh session's puts
        before that are not routed to them), at most `timeout_s`; whether all were known."""
        try:
            pubs = [self.session.declare_publisher(k) for k in keys]
        except zenoh.ZError as e:
            raise BusError(f"publisher on {keys} failed: {e}") from None
        try:
            deadline = time.monotonic() + timeout_s
            # zenoh's stubs call matching_status a bool; it is a MatchingStatus
            while not all(p.matching_status.matching for p in pubs):  # type: ignore[attr-defined]
                if time.monotonic() >= deadline:
                    return False
                time.sleep(0.01)
            return True
        finally:
            for p in pubs:
                p.undeclare()

    def subscribe(self, key: str, cb: RawCallback) -> Any:
        def on_sample(s: zenoh.Sample) -> None:
            cb(str(s.key_expr), s.payload.to_bytes())

        try:
            return self.session.declare_subscriber(key, on_sample)
        except zenoh.ZError as e:
            raise BusError(f"cannot subscribe to {key}: {e}") from None

    def queryable(self, key: str, handler: RawQueryHandler) -> Any:
        def on_query(q: zenoh.Query) -> None:
            # `with q` finalises the query on exit even if a traceback keeps the object alive
            with q:
                payload = q.payload.to_bytes() if q.payload is not None else None
                params = dict(_params(q.parameters))
                try:
                    replies = handler(str(q.key_expr), payload, params)
                except MessageError as e:
                    q.reply_err(str(e).encode())
                    return
                except Exception as e:  # noqa: BLE001 - answer the caller instead of timing out
                    q.reply_err(f"internal error: {e}".encode())
                    return
                for k, data in replies:
                    q.reply(k, data)

        try:
            return self.session.declare_queryable(key, on_query)
        except zenoh.ZError as e:
            raise BusError(f"cannot declare queryable {key}: {e}") from None

    def get(self, selector: str, payload: bytes | None, timeout_s: float) -> list[RawReply]:
        out = []
        try:
            for r in self.session.get(selector, payload=payload, timeout=timeout_s):
                if r.ok is not None:
                    out.append(RawReply(str(r.ok.key_expr), r.ok.payload.to_bytes(), True))
                elif r.err is not None:
                    out.append(RawReply(selector, r.err.payload.to_bytes(), False))
        except zenoh.ZError as e:
            raise BusError(f"get {selector} failed: {e}") from None
        return out

    def token(self, key: str) -> Any:
        return self.session.liveliness().declare_token(key)

    def alive(self, key: str, timeout_s: float) -> list[str]:
        return [
            str(r.ok.key_expr)
            for r in self.session.liveliness().get(key, timeout=timeout_s)
            if r.ok
        ]

    def watch_alive(self, key: str, cb: Callable[[str, bool], None]) -> Any:
        def on_sample(s: zenoh.Sample) -> None:
            cb(str(s.key_expr), s.kind == zenoh.SampleKind.PUT)

        return self.session.liveliness().declare_subscriber(key, on_sample, history=True)

    def undeclare(self, handle: Any) -> None:
        if not self._closed:
            try:
                handle.undeclare()
            except zenoh.ZError as e:
                raise BusError(f"cannot undeclare {handle}: {e}") from None

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self.session.close()


def _params(p: Any) -> list[tuple[str, str]]:
    text = str(p)
    return [tuple(kv.split("=", 1)) if "=" in kv else (kv, "") for kv in text.split(";") if kv]  # type: ignore[misc]


# ---------------------------------------------------------------- in memory


class MemoryTransport:
    """In-process delivery with zenoh's key-expression matching; synchronous callbacks."""

    def __init__(self) -> None:
        self._subs: list[tuple[zenoh.KeyExpr, RawCallback]] = []
        self._queryables: list[tuple[zenoh.KeyExpr, RawQueryHandler]] = []
        self._tokens: list[str] = []
        self._watchers: list[tuple[zenoh.KeyExpr, Callable[[str, bool], None]]] = []
        self._lock = threading.Lock()

    def put(self, key: str, payload: bytes, express: bool = True) -> None:
        ke = zenoh.KeyExpr(key)
        with self._lock:
            subs = [cb for k, cb in self._subs if k.intersects(ke)]
        for cb in subs:
            cb(key, payload)

    def matched(self, keys: list[str], timeout_s: float) -> bool:
        """Delivery here is synchronous: nothing to wait for; whether each key has one."""
        with self._lock:
            return all(any(k.intersects(zenoh.KeyExpr(key)) for k, _ in self._subs) for key in keys)

    def subscribe(self, key: str, cb: RawCallback) -> Any:
        with self._lock:
            self._subs.append((zenoh.KeyExpr(key), cb))
        return (key, cb)

    def queryable(self, key: str, handler: RawQueryHandler) -> Any:
        with self._lock:
            self._queryables.append((zenoh.KeyExpr(key), handler))
        return (key, handler)

    def get(self, selector: str, payload: bytes | None, timeout_s: float) -> list[RawReply]:
        key, _, params_text = selector.partition("?")
        ke = zenoh.KeyExpr(key)
        params = dict(_params(params_text))
        with self._lock:
            handlers = [(k, h) for k, h in self._queryables if k.intersects(ke)]
        out = []
        for k, h in handlers:
            try:
                out += [RawReply(rk, data, True) for rk, data in h(str(k), payload, params)]
            except MessageError as e:
                out.append(RawReply(str(k), str(e).encode(), False))
        return out

    def token(self, key: str) -> Any:
        with self._lock:
            self._tokens.append(key)
        self._tell(key, True)
        return _MemoryToken(self, key)

    def watch_alive(self, key: str, cb: Callable[[str, bool], None]) -> Any:
        ke = zenoh.KeyExpr(key)
        with self._lock:
            self._watchers.append((ke, cb))
            now = [t for t in self._tokens if zenoh.KeyExpr(t).intersects(ke)]
        for t in now:
            cb(t, True)
        return (key, cb)

    def _tell(self, key: str, alive: bool) -> None:
        ke = zenoh.KeyExpr(key)
        with self._lock:
            cbs = [cb for k, cb in self._watchers if k.intersects(ke)]
        for cb in cbs:
            cb(key, alive)

    def alive(self, key: str, timeout_s: float) -> list[str]:
        ke = zenoh.KeyExpr(key)
        return [t for t in self._tokens if zenoh.KeyExpr(t).intersects(ke)]

    def undeclare(self, handle: Any) -> None:
        with self._lock:
            self._subs = [s for s in self._subs if s[1] is not handle[1]]
            self._queryables = [q for q in self._queryables if q[1] is not handle[1]]

    def close(self) -> None:
        with self._lock:
            self._subs.clear()
            self._queryables.clear()
            self._tokens.clear()


class _MemoryToken:
    def __init__(self, t: MemoryTransport, key: str) -> None:
        self._t, self.key = t, key

    def undeclare(self) -> None:
        with self._t._lock:
            gone = self.key in self._t._tokens
            if gone:
                self._t._tokens.remove(self.key)
        if gone:
            self._t._tell(self.key, False)


def memory_bus(robot: str = "r1", transport: MemoryTransport | None = None) -> Bus:
    return Bus(transport or MemoryTransport(), robot)


# ---------------------------------------------------------------- command line


def add_bus_args(parser: argparse.ArgumentParser) -> None:
    """The bus flags every kinbot program accepts."""
    g = parser.add_argument_group("bus")
    g.add_argument("--config", type=Path, help=f"zenoh JSON5 config (default {DEFAULT_CONFIG})")
    g.add_argument("--connect", action="append", metavar="ENDPOINT", help="e.g. tcp/127.0.0.1:7447")
    g.add_argument("--listen", action="append", metavar="ENDPOINT")
    g.add_argument(
        "--cfg",
        action="append",
        default=[],
        metavar="KEY:VALUE",
        help="zenoh config override, e.g. 'scouting/multicast/enabled:false'",
    )
    g.add_argument("--robot", default="r1", help="robot name in kinbot/<robot>/... keys")


def open_bus(
    connect: str | Endpoints = (),
    robot: str = "r1",
    config: str | Path | None = None,
    listen: Endpoints = (),
    overrides: Endpoints = (),
    mode: str | None = None,
) -> Bus:
    """A bus session on zenoh for `robot`'s keys; the rest as in `zenoh_config`
    (`open_bus("tcp/127.0.0.1:7447")` joins a router)."""
    return Bus(ZenohTransport(zenoh_config(config, connect, listen, overrides, mode)), robot)


def bus_from_args(args: argparse.Namespace) -> Bus:
    """The bus the flags of `add_bus_args` ask for."""
    return open_bus(args.connect or (), args.robot, args.config, args.listen or (), args.cfg)
