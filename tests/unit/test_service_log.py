"""The services' log lines are logfmt: every line parses back to the keys and values logged."""

from __future__ import annotations

import logging
import sys

import pytest

from common.service import LogfmtFormatter

ESCAPES = {"\\": "\\", '"': '"', "n": "\n", "r": "\r", "t": "\t"}


def parse_logfmt(line: str) -> dict[str, str]:
    """A strict reference parser: `key=value` pairs separated by single spaces, a value bare
    (up to the next space) or double-quoted with \\\\ \\" \\n \\r \\t \\uXXXX \\UXXXXXXXX escapes."""
    out: dict[str, str] = {}
    i = 0
    while i < len(line):
        eq = line.index("=", i)
        key = line[i:eq]
        assert key and " " not in key and '"' not in key, f"bad key {key!r} in {line!r}"
        i = eq + 1
        if i < len(line) and line[i] == '"':
            i += 1
            value = []
            while line[i] != '"':
                c = line[i]
                if c == "\\":
                    e = line[i + 1]
                    if e in ESCAPES:
                        value.append(ESCAPES[e])
                        i += 2
                    else:
                        n = {"u": 4, "U": 8}[e]
                        value.append(chr(int(line[i + 2 : i + 2 + n], 16)))
                        i += 2 + n
                else:
                    assert c.isprintable(), f"raw {c!r} inside quotes in {line!r}"
                    value.append(c)
                    i += 1
            i += 1
            text = "".join(value)
        else:
            end = line.find(" ", i)
            end = len(line) if end < 0 else end
            text = line[i:end]
            assert '"' not in text and "=" not in text, f"unquoted {text!r} in {line!r}"
            i = end
        assert key not in out, f"{key} twice in {line!r}"
        out[key] = text
        if i < len(line):
            assert line[i] == " " and line[i + 1 : i + 2] != " ", f"bad separator in {line!r}"
            i += 1
    return out


def record(msg: str, fields: dict[str, object] | None = None, exc_info=None) -> logging.LogRecord:
    r = logging.LogRecord("kinbot.test", logging.WARNING, __file__, 1, "%s", (msg,), exc_info)
    if fields is not None:
        r.fields = fields  # type: ignore[attr-defined]
    return r


AWKWARD = [
    "",
    "ready",
    'he said "stop"',
    "a = b",
    "k=v",
    "two  spaces ",
    "line one\nline two\r\n\ttabbed",
    "back\\slash \\n not a newline",
    'trailing backslash \\"',
    "°, é, 北京, 🤖",
    "\u2028 and \x00 and \x1b[31m",
    "=",
    '"',
]


@pytest.mark.parametrize("text", AWKWARD)
def test_awkward_messages_and_fields_parse_back_exactly(text: str) -> None:
    fmt = LogfmtFormatter("planner")
    fields = {"reason": text, "n": 3, "ratio": 0.25, "empty": "", "path": "maps/default"}
    line = fmt.format(record(text, fields))
    assert "\n" not in line and "\r" not in line
    got = parse_logfmt(line)
    assert got["msg"] == text
    assert got["level"] == "WARNING" and got["service"] == "planner"
    assert {k: got[k] for k in fields} == {k: str(v) for k, v in fields.items()}
    assert list(got) == ["ts", "level", "service", "msg", *fields]


def test_msg_is_always_quoted_and_plain_values_are_bare() -> None:
    line = LogfmtFormatter("map_store").format(record("ready", {"version": 2, "site": "lab"}))
    assert line.endswith(' level=WARNING service=map_store msg="ready" version=2 site=lab')


def test_an_exception_stays_on_the_line_and_parses_back() -> None:
    try:
        raise ValueError('bad "value"\nsecond line')
    except ValueError:
        exc_info = sys.exc_info()
    fmt = LogfmtFormatter("sim")
    line = fmt.format(record("failed", {"step": 1}, exc_info))
    assert "\n" not in line
    got = parse_logfmt(line)
    assert got["exc"] == fmt.formatException(exc_info)
    assert got["exc"].endswith('ValueError: bad "value"\nsecond line') and got["step"] == "1"


def test_keys_that_would_break_the_line_are_made_safe() -> None:
    got = parse_logfmt(LogfmtFormatter("x").format(record("m", {"a b": 1, "c=d": 2, "": 3})))
    assert (got["a_b"], got["c_d"], got["_"]) == ("1", "2", "3")
