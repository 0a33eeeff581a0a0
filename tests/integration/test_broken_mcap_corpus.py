"""The broken MCAP corpus (tests/data/broken/mcap, written by make.py beside it) given to the
recorder's commands: each file is refused with one `error:` line and exit status 2, or read up to
its damage with one note; `recover` leaves a whole file or none. Real processes, loopback."""

from __future__ import annotations

import importlib.util
import subprocess
from pathlib import Path

import pytest
from mcap.reader import make_reader

from tests.support import DATA, PY, ROOT, Heard, bus_args, wait_until

CORPUS = DATA / "broken" / "mcap"

REFUSED = {  # file -> what the error line says
    "empty.mcap": "empty file",
    "not-mcap.mcap": "not an MCAP recording",
    "truncated-header.mcap": "nothing readable (no complete chunk)",
}
DAMAGED = {  # file -> (messages read, what the note says)
    "truncated-in-chunk.mcap": (4, "unfinished (writer stopped before the summary); read 4"),
    "bad-crc.mcap": (4, "damaged, a chunk fails its CRC; read 4"),
    "huge-chunk.mcap": (4, "CHUNK record has length 1099511627776, more than the file holds"),
    "huge-uncompressed-chunk.mcap": (4, "a chunk claims 1099511627776 bytes uncompressed"),
}


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [PY, "-m", "services.recorder", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
        start_new_session=True,
    )


def _lines(text: str) -> list[str]:
    return [ln for ln in text.splitlines() if ln.strip()]


def test_the_corpus_is_what_its_script_writes():
    spec = importlib.util.spec_from_file_location("make_corpus", CORPUS / "make.py")
    assert spec is not None and spec.loader is not None
    make = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(make)
    files = make.corpus()
    assert set(files) == set(REFUSED) | set(DAMAGED) | {"garbage-payloads.mcap"}
    for name, data in files.items():
        assert (CORPUS / name).read_bytes() == data, name


@pytest.mark.parametrize("name", sorted(REFUSED))
def test_a_file_with_nothing_readable_is_refused_in_one_line(name, tmp_path):
    path = CORPUS / name
    before = path.read_bytes()
    out = tmp_path / "out.mcap"
    for args in (
        ("info", str(path)),
        ("info", "--verify", str(path)),
        ("replay", str(path), "--connect", "tcp/127.0.0.1:1"),
        ("recover", str(path), str(out)),
    ):
        p = run(*args)
        assert p.returncode == 2, (args, p.stderr)
        assert _lines(p.stderr) == [f"error: {path}: {REFUSED[name]}"], (args, p.stderr)
        assert p.stdout == "", (args, p.stdout)
    assert path.read_bytes() == before
    assert list(tmp_path.iterdir()) == []  # recover left nothing, not even a temporary file


@pytest.mark.parametrize("name", sorted(DAMAGED))
def test_a_damaged_file_is_read_up_to_its_damage_with_one_note(name, tmp_path):
    path = CORPUS / name
    n, note = DAMAGED[name]
    info = run("info", "--verify", str(path))
    assert info.returncode == 0, info.stderr
    assert len(_lines(info.stderr)) == 1 and note in info.stderr, info.stderr
    assert info.stdout.startswith(f"{path}: {n} messages,"), info.stdout

    out = tmp_path / "fixed.mcap"
    rc = run("recover", str(path), str(out))
    assert rc.returncode == 0 and "Traceback" not in rc.stderr, rc.stderr
    assert rc.stdout.startswith(f"recovered {n} messages") and note in rc.stdout, rc.stdout
    assert [p.name for p in tmp_path.iterdir()] == ["fixed.mcap"]
    with open(out, "rb") as f:  # a finished file: summary, and every CRC holds
        reader = make_reader(f, validate_crcs=True)
        assert reader.get_summary() is not None
        assert sum(1 for _ in reader.iter_messages()) == n
    again = run("info", "--verify", str(out))
    assert again.returncode == 0 and again.stderr == "", again.stderr
    assert again.stdout.startswith(f"{out}: {n} messages,"), again.stdout


def test_recover_never_replaces_an_existing_file(tmp_path):
    out = tmp_path / "taken.mcap"
    out.write_bytes(b"someone else's file")
    rc = run("recover", str(CORPUS / "truncated-in-chunk.mcap"), str(out))
    assert rc.returncode == 2 and _lines(rc.stderr) == [
        f"error: {out} exists: recover writes a new file, give another OUT"
    ], rc.stderr
    assert out.read_bytes() == b"someone else's file"
    assert [p.name for p in tmp_path.iterdir()] == ["taken.mcap"]


def _replay(router: str, path: Path) -> tuple[subprocess.CompletedProcess[str], list[str]]:
    heard = Heard(router, "kinbot/r9/**")
    try:
        rp = run(
            "replay", str(path), "--rate", "20", "--remap", "kinbot/r1=kinbot/r9", *bus_args(router)
        )
        sent = (
            int(rp.stderr.rsplit("replayed ", 1)[-1].split()[0]) if "replayed " in rp.stderr else -1
        )
        assert wait_until(lambda: len(heard) >= sent, 60)
    finally:
        heard.close()
    return rp, [k for k, _ in heard.got()]


def test_replay_of_a_damaged_file_sends_what_comes_before_the_damage(router):
    path = CORPUS / "huge-chunk.mcap"
    rp, got = _replay(router, path)
    assert rp.returncode == 0 and "Traceback" not in rp.stderr, rp.stderr
    assert sum(DAMAGED["huge-chunk.mcap"][1] in ln for ln in _lines(rp.stderr)) == 1, rp.stderr
    assert len(got) == 4 and "replayed 4 messages" in rp.stderr, rp.stderr


def test_garbage_payloads_in_a_valid_file_are_counted_and_kept_off_the_bus(router, tmp_path):
    path = CORPUS / "garbage-payloads.mcap"
    info = run("info", "--verify", str(path))
    assert info.returncode == 0 and info.stderr == "", info.stderr  # the file itself is sound
    rp, got = _replay(router, path)
    assert rp.returncode == 0 and "Traceback" not in rp.stderr, rp.stderr
    assert got == ["kinbot/r9/goal"] * 6  # the goals only
    (line,) = [ln for ln in _lines(rp.stderr) if "do not match the current schema" in ln]
    assert line.startswith("6 of 12 messages") and "kinbot/r9/odom: 6 codec" in line, line
