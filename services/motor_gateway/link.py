"""Serial link to the wheel firmware (pyserial), without any bus.

`MotorLink` owns the port in one I/O thread and exposes a thread-safe API:

    link = MotorLink(LinkConfig(port="/dev/ttyUSB0"), on_state=..., on_odom=...)
    link.start()
    link.command("forward", 100, command_id=7)   # or "left"/"right" degrees, "pause",
    link.command("pause")                         # "resume", "stop"
    link.stop()

Each motion is sent as a frame, checked against the firmware's echo (resent on a
mismatch), and only then committed (safe protocol, see firmware/PROTOCOL.md). After
`max_retries` failed attempts the link declares a fault and stops the motors. Motions run
one after another; pause and stop jump the queue (a pause also holds queued motions until
resume, a stop drops them). While moving, the travelled distance is polled (`poll_moving_s`,
20 Hz by default) and odometry is dead-reckoned from the wheel counts; when idle, polls
continue more slowly, and any frame feeds the firmware watchdog. When the device
disappears the link reports `link_ok=False`, keeps retrying, and on return sends a stop
before anything else.

Callbacks run on the I/O thread and receive plain dicts shaped like the MotorState and
Odometry messages; they must return quickly.
"""

from __future__ import annotations

import contextlib
import logging
import math
import termios
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypedDict

import serial
from typing_extensions import Unpack

from common.messages import MotorState, MotorStateState, Odometry
from common.waiting import Deadline
from services.motor_gateway.odometry import CountUnwrapper, DeadReckoning
from services.motor_gateway.protocol import (
    SAFE_LEN,
    STATUS_LEN,
    AnyFrame,
    Frame,
    FrameType,
    Mode,
    Nak,
    Parser,
    Reason,
    State,
    Status,
    commit_for,
    encode,
)

log = logging.getLogger(__name__)

# what a vanished device raises from pyserial (termios.error is not an OSError)
IO_ERRORS = (serial.SerialException, OSError, termios.error)

StateCallback = Callable[[MotorState], None]
OdomCallback = Callable[[Odometry], None]

KINDS = {"forward": FrameType.FORWARD, "left": FrameType.LEFT, "right": FrameType.RIGHT}
COMMAND_KINDS = ("forward", "left", "right", "pause", "resume", "stop")
MAX_QUEUED = 64  # motions waiting their turn; the navigator sends one at a time
STATE_NAMES: dict[int, MotorStateState] = {
    State.IDLE: "idle",
    State.MOVING: "moving",
    State.PAUSED: "paused",
    State.DONE: "done",
    State.FAULT: "fault",
    State.STOPPED: "stopped",
}
REASONS = {
    Reason.NONE: "",
    Reason.REACHED: "target reached",
    Reason.WATCHDOG: "firmware watchdog: link silent",
    Reason.STOP: "stop",
    Reason.STALL: "stall: no encoder edges",
    Reason.PAUSE: "pause",
    Reason.STARTED: "",
    Reason.RESUMED: "",
}


class LinkError(Exception):
    """Base of the link's errors (raised to callers only for bad arguments)."""


class CommandError(LinkError, ValueError):
    """A command that cannot be sent (unknown kind, magnitude out of range)."""


class _Lost(Exception):
    """The serial device vanished or failed (internal)."""


@dataclass
class LinkConfig:
    port: str = "/dev/ttyUSB0"
    baudrate: int = 9600
    reply_timeout_s: float = 0.06  # wait beyond the reply's own transmission time
    max_retries: int = 5  # attempts per exchange before a fault
    poll_moving_s: float = 0.05  # status polls while moving or paused
    poll_idle_s: float = 0.1  # ... otherwise (odometry stays >= 10 Hz)
    # before a motion, the wheels must have shown no new encoder edge for rest_quiet_s (at
    # most rest_wait_s): the encoders have one channel, and the firmware counts their edges in
    # the direction of the last drive, so a wheel still coasting when a motion reverses it is
    # counted backwards (a turn right after an obstacle stop: 2-5 degrees of odometry heading)
    rest_quiet_s: float = 0.12
    rest_wait_s: float = 1.0
    heartbeat_s: float = 0.2  # a heartbeat if nothing else was sent for this long
    reconnect_s: float = 0.25
    lost_after_failures: int = 8  # consecutive unanswered exchanges => link_ok False
    wheel_circumference_m: float = 0.471230
    counts_per_rev: int = 40
    track_m: float = 0.36

    def __post_init__(self) -> None:
        for name in (
            "baudrate",
            "reply_timeout_s",
            "poll_moving_s",
            "poll_idle_s",
            "heartbeat_s",
            "reconnect_s",
            "rest_quiet_s",
            "rest_wait_s",
            "wheel_circumference_m",
            "track_m",
        ):
            if getattr(self, name) <= 0:
                raise ValueError(f"LinkConfig.{name} must be > 0, got {getattr(self, name)}")
        if self.max_retries < 1:
            raise ValueError(f"LinkConfig.max_retries must be >= 1, got {self.max_retries}")

    @property
    def byte_s(self) -> float:
        return 10.0 / self.baudrate


class _Change(TypedDict, total=False):
    """The fields of MotorState a change sets (mypy checks them against MotorState)."""

    command_id: int
    state: MotorStateState
    reason: str
    travelled: int
    target: int
    link_ok: bool
    held_by: str


@dataclass
class _Command:
    kind: str
    magnitude: int = 0
    command_id: int = 0


@dataclass
class LinkStats:
    frames_sent: int = 0
    bad_replies: int = 0  # valid frames that did not answer the request (stale)
    rejected: int = 0  # frames dropped by the parser (bad CRC, unknown type, gap)
    timeouts: int = 0
    resends: int = 0
    faults: int = 0
    reconnects: int = 0
    commands: int = 0
    held_resumes: int = 0  # resumes ignored while a person's stop held the wheels
    errors: int = 0  # exceptions survived by the I/O thread
    unsettled: int = 0  # motions sent after rest_wait_s with the wheels still turning


class MotorLink:
    def __init__(
        self,
        config: LinkConfig | None = None,
        on_state: StateCallback | None = None,
        on_odom: OdomCallback | None = None,
    ) -> None:
        self.cfg = config or LinkConfig()
        self._port = self.cfg.port
        self._on_state = on_state
        self._on_odom = on_odom
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._queue: deque[_Command] = deque()
        self._logged: set[type] = set()  # exception types already logged by the I/O thread
        self._pause_requested = False
        self._running = False
        self._thread: threading.Thread | None = None
        self._ser: serial.Serial | None = None
        self._parser = Parser(Mode.SAFE)
        self._seq = 0
        self._last_tx = 0.0
        self._poll_at = 0.0  # when the last poll was due (monotonic s)
        self._failures = 0
        self.stats = LinkStats()
        # motion being executed
        self._active: _Command | None = None
        self._active_seq: int | None = None
        self._deferred: _Command | None = None  # paused before it was committed
        self._hold = False  # a pause holds queued motions until resume or stop
        self._held_by = ""  # a person's stop (OperatorStop): nothing moves until released
        self._cmd_paused = False  # a pause from the commands not yet resumed
        self._state: MotorState = {
            "stamp_ns": time.time_ns(),
            "command_id": 0,
            "state": "idle",
            "reason": "",
            "travelled": 0,
            "target": 0,
            "link_ok": False,
            "held_by": "",
        }
        self._odom = DeadReckoning(self.cfg.track_m)
        self._odom_seq = 0
        self._unwrap = (CountUnwrapper(), CountUnwrapper())
        self._count_m = self.cfg.wheel_circumference_m / self.cfg.counts_per_rev
        self._moving = False
        self._last_edge_s = -math.inf  # monotonic s of the last poll that saw the wheels turn

    # -- public API (any thread) -------------------------------------------------------
    @property
    def port(self) -> str:
        with self._lock:
            return self._port

    def set_port(self, port: str) -> None:
        """Open `port` from the next (re)connect on (a simulator restarted on a new pty); an
        open port is kept until it is lost. "" opens nothing until a port is set."""
        with self._lock:
            self._port = port

    def start(self) -> None:
        with self._lock:
            if self._running:
                return
            self._running = True
        self._thread = threading.Thread(target=self._run, name="motor-link", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the I/O thread (sends a last stop frame if the port is open)."""
        with self._wake:
            self._running = False
            self._wake.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None

    def command(self, kind: str, magnitude: int = 0, command_id: int = 0) -> None:
        """Queue a MotionCommand. Motions run one after another (each waits until the one
        before is done, faulted or stopped); pause and stop go ahead of everything queued;
        a pause also holds the queued motions until resume; stop drops them."""
        if kind not in COMMAND_KINDS:
            raise CommandError(f"MotionCommand.kind must be one of {COMMAND_KINDS}, got {kind!r}")
        if kind in KINDS and not 0 <= magnitude <= 0xFFFF:
            raise CommandError(f"MotionCommand.magnitude must be 0..65535, got {magnitude}")
        cmd = _Command(kind, int(magnitude), int(command_id))
        with self._wake:
            held = bool(self._held_by)
            if kind == "stop":
                self._queue.clear()  # nothing queued before a stop should still run
                self._queue.appendleft(cmd)
                self._cmd_paused = False
                self._pause_requested = held  # motions after the stop still wait for a release
            elif kind == "pause":
                self._cmd_paused = True
                self._pause_requested = True
                self._queue.appendleft(cmd)
            else:
                if len(self._queue) >= MAX_QUEUED:
                    raise CommandError(f"{MAX_QUEUED} commands already queued: {kind} refused")
                if kind == "resume":
                    self._cmd_paused = False
                    if held:
                        self.stats.held_resumes += 1  # the person's stop outranks it
                        self.stats.commands += 1
                        return
                    self._pause_requested = False
                self._queue.append(cmd)
            self.stats.commands += 1
            self._wake.notify_all()

    def hold(self, by: str) -> None:
        """A person's stop: pause now and move nothing (resumes are ignored, motions wait
        paused before start) until release(). Stop commands still go through."""
        with self._wake:
            self._held_by = by or "operator"
            self._pause_requested = True
            self._queue.appendleft(_Command("pause", 0, 0))
            self._wake.notify_all()
        self._set_state(held_by=self._held_by)

    def release(self) -> None:
        """End a person's stop. The motion resumes unless a pause from the commands (the
        obstacle watch's) is still outstanding: then that pause's own resume moves on."""
        with self._wake:
            if not self._held_by:
                return
            self._held_by = ""
            if not self._cmd_paused:
                self._pause_requested = False
                self._queue.append(_Command("resume", 0, 0))
            self._wake.notify_all()
        self._set_state(held_by="")

    def forward(self, cm: int, command_id: int = 0) -> None:
        self.command("forward", cm, command_id)

    def left(self, deg: int, command_id: int = 0) -> None:
        self.command("left", deg, command_id)

    def right(self, deg: int, command_id: int = 0) -> None:
        self.command("right", deg, command_id)

    def pause(self) -> None:
        self.command("pause")

    def resume(self) -> None:
        self.command("resume")

    def halt(self) -> None:
        self.command("stop")

    def state(self) -> MotorState:
        """The latest MotorState."""
        with self._lock:
            return self._state.copy()

    def odometry(self) -> Odometry:
        with self._lock:
            return self._odom_msg()

    # -- state helpers (I/O thread) ------------------------------------------------------
    def _set_state(self, **kw: Unpack[_Change]) -> None:
        with self._lock:
            changed = any(self._state.get(k) != v for k, v in kw.items())
            self._state.update(kw)
            self._state["stamp_ns"] = time.time_ns()
            msg = self._state.copy()
        if changed and self._on_state is not None:
            self._on_state(msg)

    def _odom_msg(self) -> Odometry:
        o = self._odom
        return {
            "stamp_ns": time.time_ns(),
            "seq": self._odom_seq,
            "x": o.x,
            "y": o.y,
            "theta": o.theta,
            "left_m": o.left_m,
            "right_m": o.right_m,
            "moving": self._moving,
        }

    def _next_seq(self) -> int:
        self._seq = (self._seq + 1) & 0xFF
        return self._seq

    # -- serial --------------------------------------------------------------------------
    def _open(self) -> bool:
        if not self.port:
            return False
        try:
            ser = serial.Serial(self.port, self.cfg.baudrate, timeout=0.005, write_timeout=1.0)
        except IO_ERRORS as exc:
            log.debug("open %s failed: %s", self.port, exc)
            return False
        with contextlib.suppress(*IO_ERRORS):
            ser.reset_input_buffer()
        self._ser = ser
        self._parser = Parser(Mode.SAFE)
        self._failures = 0
        for u in self._unwrap:
            u.reset()  # the firmware may have rebooted: re-baseline, do not jump
        return True

    def _close(self) -> None:
        if self._ser is not None:
            with contextlib.suppress(*IO_ERRORS):
                self._ser.close()
        self._ser = None

    def _write(self, data: bytes) -> None:
        ser = self._ser
        if ser is None:
            raise _Lost("port closed")
        try:
            ser.reset_input_buffer()  # anything waiting is a stale reply
            ser.write(data)
        except IO_ERRORS as exc:
            raise _Lost(str(exc)) from exc
        self._parser.reset()
        self._last_tx = time.monotonic()
        self.stats.frames_sent += 1

    def _read_frames(self, want: int = 1) -> tuple[list[AnyFrame], int]:
        """The frames completed by what came in, and how many bytes that was: waits for `want`
        bytes (a whole reply: one wake-up, not one a byte at 9600 baud) or 5 ms."""
        ser = self._ser
        if ser is None:
            raise _Lost("port closed")
        try:
            data = ser.read(max(1, want, ser.in_waiting))  # returns after <= 5 ms
        except (*IO_ERRORS, TypeError) as exc:
            raise _Lost(str(exc)) from exc
        if not data:
            return [], 0
        before = self._parser.rejects
        frames = self._parser.feed(data)
        self.stats.rejected += self._parser.rejects - before
        return frames, len(data)

    def _exchange(self, frame: Frame, reply_len: int) -> AnyFrame | None:
        """Send one frame, return its reply (matching seq) or None on timeout/garbage."""
        raw = encode(frame)
        self._write(raw)
        wire = (len(raw) + reply_len) * self.cfg.byte_s
        deadline = Deadline(wire + self.cfg.reply_timeout_s)
        missing = reply_len
        while not deadline.expired():
            frames, n = self._read_frames(missing)
            missing = max(1, missing - n)
            for f in frames:
                if isinstance(f, Status):
                    if frame.type == FrameType.STATUS_REQ and f.req == frame.seq:
                        self._failures = 0
                        return f
                elif f.seq == frame.seq and (f.type == frame.type or f.type == FrameType.NAK):
                    self._failures = 0
                    return f
                self.stats.bad_replies += 1
        self.stats.timeouts += 1
        self._failures += 1
        if self._failures >= self.cfg.lost_after_failures and self._state["link_ok"]:
            self._set_state(link_ok=False, reason="no reply from firmware")
        return None

    def _confirmed(self, frame: Frame) -> Frame | None:
        """Exchange until the exact echo (or a NAK) comes back, up to max_retries."""
        for attempt in range(self.cfg.max_retries):
            if attempt:
                self.stats.resends += 1
            r = self._exchange(frame, SAFE_LEN)
            if isinstance(r, Frame) and (r == frame or r.type == FrameType.NAK):
                if not self._state["link_ok"]:
                    self._set_state(link_ok=True)
                return r
        return None

    # -- commands ------------------------------------------------------------------------
    def _fault(self, reason: str) -> None:
        """Declare a fault and make sure the wheels are stopped."""
        self.stats.faults += 1
        with self._lock:
            self._active = None
            self._active_seq = None
            self._deferred = None
            self._hold = False
        self._set_state(state="fault", reason=reason)
        for _ in range(3):
            r = self._confirmed(Frame(FrameType.STOP, self._next_seq()))
            if r is not None and r.type == FrameType.STOP:
                return
        log.warning("stop after fault not acknowledged; firmware watchdog will stop")

    def _two_phase(self, type_: int, magnitude: int) -> tuple[str, int]:
        """Send a motion-starting frame and commit it. Returns (outcome, seq) where
        outcome is "ok", "deferred" (pause requested before the commit), "cancelled"
        (a stop is queued), "nak:<code>" or "fault"."""
        attempts = 0
        while attempts < self.cfg.max_retries:
            attempts += 1
            seq = self._next_seq()
            motion = Frame(type_, seq, magnitude)
            echo = self._confirmed(motion)
            if echo is None:
                return "fault", seq
            if echo.type == FrameType.NAK:
                return f"nak:{echo.arg}", seq
            with self._lock:
                if self._queue and self._queue[0].kind == "stop":
                    return "cancelled", seq
                if self._pause_requested:
                    return "deferred", seq  # never commit after a pause was asked for
            ack = self._confirmed(commit_for(motion))
            if ack is None:
                return "fault", seq
            if ack.type == FrameType.COMMIT:
                return "ok", seq
            # NAK: the pending frame expired or did not match; start over with a new seq
            self.stats.resends += 1
        return "fault", 0

    def _run_motion(self, cmd: _Command) -> None:
        self._settle()
        outcome, seq = self._two_phase(KINDS[cmd.kind], cmd.magnitude)
        ident: _Change = {"command_id": cmd.command_id, "target": cmd.magnitude, "travelled": 0}
        if outcome == "ok":
            with self._lock:
                self._active, self._active_seq, self._deferred = cmd, seq, None
            self._set_state(**(ident | {"state": "moving", "reason": ""}))
        elif outcome == "deferred":
            with self._lock:
                self._deferred, self._active, self._active_seq = cmd, None, None
            self._set_state(**(ident | {"state": "paused", "reason": "paused before start"}))
        elif outcome == "cancelled":
            self._set_state(**ident)  # the queued stop reports the state
        elif outcome.startswith("nak:"):
            self._set_state(**ident)
            self._fault(f"firmware refused the command ({outcome})")
        else:
            self._set_state(**ident)
            self._fault(f"no acknowledgement after {self.cfg.max_retries} attempts")

    def _run_pause(self) -> None:
        r = self._confirmed(Frame(FrameType.PAUSE, self._next_seq()))
        if r is None:
            self._fault("pause not acknowledged")
            return
        held: _Command | None = None
        with self._lock:
            active = self._active is not None or self._deferred is not None
            if not active:
                # the next queued motion becomes the paused one: resume starts it
                for i, c in enumerate(self._queue):
                    if c.kind in KINDS:
                        held = c
                        del self._queue[i]
                        break
                self._deferred = held
            self._hold = active or held is not None  # an idle pause blocks nothing
        if active:
            self._set_state(state="paused", reason="operator stop" if self._held_by else "pause")
        elif held is not None:
            self._set_state(
                state="paused",
                reason="paused before start",
                command_id=held.command_id,
                target=held.magnitude,
                travelled=0,
            )

    def _run_resume(self) -> None:
        with self._lock:
            self._hold = False
            deferred = self._deferred
            active = self._active
        if deferred is not None:
            self._run_motion(deferred)
            return
        if active is None or self._state["state"] != "paused":
            return  # nothing to resume: not an error (a resume may race a done)
        outcome, seq = self._two_phase(FrameType.RESUME, 0)
        if outcome == "ok":
            with self._lock:
                self._active_seq = seq
            self._set_state(state="moving", reason="")
        elif outcome in ("deferred", "cancelled"):
            return  # still paused; a queued pause or stop follows
        elif outcome == f"nak:{Nak.NOT_PAUSED}":
            self._fault("firmware is not paused (motion was aborted)")
        else:
            self._fault(f"resume not acknowledged ({outcome})")

    def _run_stop(self) -> None:
        with self._lock:
            self._active = self._active_seq = self._deferred = None
            self._hold = False
        r = self._confirmed(Frame(FrameType.STOP, self._next_seq()))
        if r is None:
            self._fault("stop not acknowledged")
            return
        self._set_state(state="stopped", reason="stop")

    # -- polling -------------------------------------------------------------------------
    def _settle(self) -> None:
        """Poll until no encoder edge came for `rest_quiet_s`, at most `rest_wait_s`."""
        deadline = Deadline(self.cfg.rest_wait_s)
        while time.monotonic() - self._last_edge_s < self.cfg.rest_quiet_s:
            if deadline.expired():
                self.stats.unsettled += 1
                return
            self._poll()

    def _poll(self) -> None:
        seq = self._next_seq()
        r = self._exchange(Frame(FrameType.STATUS_REQ, seq), STATUS_LEN)
        if not isinstance(r, Status):
            return
        if not self._state["link_ok"]:
            self._set_state(link_ok=True)
        dl = self._unwrap[0].delta(r.left) * self._count_m
        dr = self._unwrap[1].delta(r.right) * self._count_m
        with self._lock:
            self._odom.update(dl, dr)
            self._moving = r.state == State.MOVING or dl != 0.0 or dr != 0.0
            if self._moving:
                self._last_edge_s = time.monotonic()
            self._odom_seq += 1
            msg = self._odom_msg()
            active_seq = self._active_seq
        if self._on_odom is not None:
            self._on_odom(msg)
        if active_seq is None or r.cmd != active_seq:
            return
        name = STATE_NAMES.get(r.state, "fault")
        try:
            reason = REASONS[Reason(r.reason)]
        except ValueError:
            reason = f"firmware reason code {r.reason}"
        if name == "moving" and self._state["state"] == "paused":
            return  # a pause is acknowledged but this poll raced it
        update: _Change = {"travelled": r.travelled}
        if name in ("done", "fault", "stopped"):
            with self._lock:
                self._active = self._active_seq = None
            if name == "fault":
                self.stats.faults += 1
            update.update({"state": name, "reason": reason})
        elif name in ("moving", "paused"):
            update["state"] = name
        self._set_state(**update)

    # -- thread --------------------------------------------------------------------------
    def _on_lost(self, why: str) -> None:
        self._close()
        with self._lock:
            was_busy = self._active is not None or self._deferred is not None
            self._active = self._active_seq = self._deferred = None
            self._hold = False
            self._queue.clear()  # nothing queued while blind may run after a replug
        if was_busy:
            self._set_state(link_ok=False, state="fault", reason=f"link lost: {why}")
        else:
            self._set_state(link_ok=False, reason=f"link lost: {why}")

    def _connect(self) -> bool:
        if not self._open():
            return False
        self.stats.reconnects += 1
        try:
            # whatever happened while we were away, the wheels stay stopped
            r = self._confirmed(Frame(FrameType.STOP, self._next_seq()))
        except _Lost as exc:
            self._on_lost(str(exc))
            return False
        if r is None:
            self._close()
            return False
        with self._lock:
            self._queue.clear()
        prev = self._state["state"]
        self._set_state(
            link_ok=True,
            state="stopped" if prev != "idle" else "idle",
            reason="reconnected" if prev != "idle" else "",
        )
        return True

    def _next_action(self) -> tuple[str, _Command | None]:
        """Wait for work: a queued command, a poll, or a heartbeat."""
        with self._wake:
            while self._running:
                cmd = self._pop_ready()
                if cmd is not None:
                    return "cmd", cmd
                busy = self._active is not None or self._state["state"] in ("moving", "paused")
                period = self.cfg.poll_moving_s if busy else self.cfg.poll_idle_s
                now = time.monotonic()
                due = self._poll_at + period
                if now >= due:
                    # a fixed schedule (odometry at 1 / period on average): re-arming from now
                    # would lose the wake-up's delay every period
                    self._poll_at = due if now - due < period else now
                    return "poll", None
                since = now - self._last_tx
                if since >= self.cfg.heartbeat_s:
                    return "heartbeat", None
                self._wake.wait(timeout=min(due - now, self.cfg.heartbeat_s - since))
            return "exit", None

    def _pop_ready(self) -> _Command | None:
        """Next command that may run now (lock held): pause/stop/resume at once, in
        order; a motion only when no motion is active, deferred or held by a pause."""
        busy = self._active is not None or self._deferred is not None or self._hold
        for i, c in enumerate(self._queue):
            if c.kind not in KINDS:
                del self._queue[i]
                return c
            if not busy:
                del self._queue[i]
                return c
            # a motion waits; keep looking for a pause/stop/resume behind it
        return None

    def _run(self) -> None:
        while True:
            with self._lock:
                if not self._running:
                    break
            if self._ser is None:
                if not self._connect():
                    with self._wake:
                        if self._running:
                            self._wake.wait(timeout=self.cfg.reconnect_s)
                continue
            action, cmd = self._next_action()
            try:
                if action == "exit":
                    break
                if action == "poll":
                    self._poll()
                elif action == "heartbeat":
                    self._exchange(Frame(FrameType.HEARTBEAT, self._next_seq()), SAFE_LEN)
                elif cmd is not None:
                    self._dispatch(cmd)
            except _Lost as exc:
                log.warning("serial device lost: %s", exc)
                self._on_lost(str(exc))
            except Exception as exc:  # one bad command must not end the link
                self.stats.errors += 1
                if type(exc) not in self._logged:
                    self._logged.add(type(exc))
                    log.exception("motor link: %s on %s; going on", type(exc).__name__, action)
        if self._ser is not None:
            with contextlib.suppress(_Lost):
                self._confirmed(Frame(FrameType.STOP, self._next_seq()))
            self._close()

    def _dispatch(self, cmd: _Command) -> None:
        if cmd.kind == "pause":
            with self._lock:
                self._pause_requested = False
            self._run_pause()
        elif cmd.kind == "stop":
            self._run_stop()
        elif cmd.kind == "resume":
            self._run_resume()
        else:
            with self._lock:
                held = self._pause_requested
                if held:
                    # a pause raced this command off the queue: hold it until resume
                    self._deferred = cmd
            if held:
                self._set_state(
                    state="paused",
                    reason="paused before start",
                    command_id=cmd.command_id,
                    target=cmd.magnitude,
                    travelled=0,
                )
                return
            self._run_motion(cmd)
