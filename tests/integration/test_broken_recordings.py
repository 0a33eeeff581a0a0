"""Every reader of a recording (info, replay, recover, the mission score, the localiser's
evaluate) reads a file cut short or left by a killed writer up to its last complete chunk, says
so once, and never ends in a traceback; only a file with nothing readable is refused."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import textwrap
from pathlib import Path

import pytest
from mcap.reader import make_reader

from common import codec
from common.gridmap import save_map_server
from common.recording import KeyWriter, RecordingError
from evaluation.demo.score import load
from evaluation.localiser.synthmap import rooms_and_corridor
from tests.integration.test_localiser_evaluate_mcap import Record, recording
from tests.support import PY, ROOT, Heard, bus_args, wait_until

EVERY = 37  # messages per chunk: the writer flushes after each EVERY messages


def records() -> list[Record]:
    """A goal, then the localiser test route of robot r7 (truth, odometry, scans)."""
    route = recording("r7", seed=5)
    goal = ("kinbot/r7/goal", {"stamp_ns": route[0][2], "x": 1.0, "y": 2.0}, route[0][2])
    return [goal, *route]


def write_chunked(path: Path, recs: list[Record], finish: bool = True) -> list[int]:
    """Write `recs` flushing a chunk after every EVERY messages; returns the file size after
    the header and after each flush."""
    with open(path, "wb") as f:
        w = KeyWriter(f, chunk_size=1 << 30)
        w.flush()
        ends = [f.tell()]
        for i, (key, msg, t) in enumerate(recs, 1):
            w.add(key, codec.encode(msg), t)
            if i % EVERY == 0:
                w.flush()
                ends.append(f.tell())
        if finish:
            w.finish()
    return ends


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, list[int], list[Record]]:
    tmp = tmp_path_factory.mktemp("broken")
    map_yaml = save_map_server(rooms_and_corridor(), tmp / "map", "map")
    recs = records()
    full = tmp / "full.mcap"
    ends = write_chunked(full, recs)
    return map_yaml, full, ends, recs


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [PY, "-m", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
        start_new_session=True,
    )


def cut(site, tmp_path: Path, where: str) -> tuple[Path, int]:
    """A copy of the full recording cut at `where`; returns it and how many messages of it are
    in complete chunks."""
    _, full, ends, recs = site
    data = full.read_bytes()
    with open(full, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    k = len(ends) // 2
    if where == "inside a chunk":
        c = chunks[k - 1]  # the k-th flushed chunk starts where the (k-1)-th flush ended
        assert c.chunk_start_offset == ends[k - 1]
        at, n = c.chunk_start_offset + c.chunk_length // 2, (k - 1) * EVERY
    elif where == "at a chunk boundary":
        at, n = ends[k], k * EVERY
    elif where == "inside the summary":
        last = chunks[-1]
        at, n = len(data) - 60, len(recs)
        assert at > last.chunk_start_offset + last.chunk_length + last.message_index_length
    else:
        raise AssertionError(where)
    out = tmp_path / f"cut-{at}.mcap"
    out.write_bytes(data[:at])
    return out, n


KILL_CHILD = textwrap.dedent("""
    import sys, time
    from tests.integration.test_broken_recordings import records, write_chunked
    recs = records()
    write_chunked(__import__("pathlib").Path(sys.argv[1]), recs[: int(sys.argv[2])], finish=False)
    print("written", flush=True)
    time.sleep(600)  # killed here, before the summary
""")


def killed_writer(site, tmp_path: Path) -> tuple[Path, int]:
    """A recording whose writer was SIGKILLed after flushing the chunks of its first messages."""
    recs = site[3]
    n = (len(recs) // 2 // EVERY) * EVERY + 5  # the last 5 messages are only in its memory
    out = tmp_path / "killed.mcap"
    p = subprocess.Popen(
        [PY, "-c", KILL_CHILD, str(out), str(n)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        assert p.stdout is not None and p.stdout.readline() == "written\n"
    finally:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait(60)
    assert p.returncode == -signal.SIGKILL
    return out, n - 5


@pytest.fixture(params=["inside a chunk", "at a chunk boundary", "inside the summary", "killed"])
def broken(request, site, tmp_path) -> tuple[Path, int]:
    if request.param == "killed":
        return killed_writer(site, tmp_path)
    return cut(site, tmp_path, request.param)


def _clean(p: subprocess.CompletedProcess[str]) -> None:
    assert "Traceback" not in p.stderr + p.stdout, p.stderr


def test_every_reader_reads_a_broken_file_up_to_its_last_complete_chunk(site, broken, tmp_path):
    map_yaml, _, _, recs = site
    path, n = broken
    prefix = recs[:n]

    info = run("services.recorder", "info", str(path))
    _clean(info)
    assert info.returncode == 0, info.stderr
    assert info.stdout.startswith(f"{path}: {n} messages,"), info.stdout
    assert info.stderr.count("unfinished") == 1, info.stderr
    assert f"read {n} messages up to the last complete chunk" in info.stderr, info.stderr

    rec = load(path, "r7")
    assert [m for _, m in rec.truth] == [m for k, m, _ in prefix if k == "kinbot/sim/r7/truth"]
    assert [m for _, m in rec.goal] == [m for k, m, _ in prefix if k == "kinbot/r7/goal"]
    assert len(rec.notes) == 1 and f"{path}: unfinished" in rec.notes[0], rec.notes

    ev = run(
        "evaluation.localiser",
        "evaluate",
        "--map",
        str(map_yaml),
        "--log",
        str(path),
        "--robot",
        "r7",
        "--json",
    )
    _clean(ev)
    assert ev.returncode == 0, ev.stderr
    assert ev.stderr.count("unfinished") == 1, ev.stderr
    scans = sum(1 for k, _, _ in prefix if k == "kinbot/r7/scan")
    assert json.loads(ev.stdout)["summary"]["scans"] == scans

    fixed = tmp_path / "fixed.mcap"
    rc = run("services.recorder", "recover", str(path), str(fixed))
    _clean(rc)
    assert rc.returncode == 0 and f"recovered {n} messages" in rc.stdout, rc.stdout + rc.stderr
    again = run("services.recorder", "info", str(fixed))
    assert again.returncode == 0 and "unfinished" not in again.stderr, again.stderr
    assert again.stdout.startswith(f"{fixed}: {n} messages,"), again.stdout


def test_replay_of_a_cut_file_puts_the_complete_chunks_on_the_bus(site, router, tmp_path):
    path, n = cut(site, tmp_path, "inside a chunk")
    recs = site[3]
    heard = Heard(router, "kinbot/r9/**")
    try:
        rp = run(
            "services.recorder",
            "replay",
            str(path),
            "--rate",
            "20",
            "--remap",
            "kinbot/r7=kinbot/r9",
            *bus_args(router),
        )
        _clean(rp)
        assert rp.returncode == 0, rp.stderr
        assert f"replayed {n} messages" in rp.stderr and rp.stderr.count("unfinished") == 1
        assert wait_until(
            lambda: len(heard) == sum(1 for k, _, _ in recs[:n] if k.startswith("kinbot/r7/")), 60
        )
    finally:
        heard.close()
    sent = [(k.replace("/r9/", "/r7/"), p) for k, p in heard.got()]
    assert sent == [(k, codec.encode(m)) for k, m, _ in recs[:n] if k.startswith("kinbot/r7/")]


@pytest.mark.parametrize("content", ["after the header", "empty", "not mcap"])
def test_a_file_with_nothing_readable_is_refused_without_a_traceback(site, tmp_path, content):
    map_yaml, full, ends, _ = site
    path = tmp_path / "nothing.mcap"
    data = {"after the header": full.read_bytes()[: ends[0]], "empty": b"", "not mcap": b"no mcap"}
    path.write_bytes(data[content])
    for args in (
        ("services.recorder", "info", str(path)),
        ("services.recorder", "replay", str(path), "--connect", "tcp/127.0.0.1:1"),
        ("services.recorder", "recover", str(path), str(tmp_path / "out.mcap")),
        ("evaluation.localiser", "evaluate", "--map", str(map_yaml), "--log", str(path)),
    ):
        p = run(*args)
        _clean(p)
        assert p.returncode == 2 and "error:" in p.stderr and str(path) in p.stderr, (
            args,
            p.stderr,
        )
    with pytest.raises(RecordingError, match=r"nothing readable|empty file|not an MCAP"):
        load(path)
    assert path.read_bytes() == data[content]  # no reader changes the file
    assert not (tmp_path / "out.mcap").exists()


def test_a_finished_recording_without_messages_is_read_without_a_note(tmp_path):
    path = tmp_path / "quiet.mcap"
    with open(path, "wb") as f:
        KeyWriter(f).finish()  # a recorder stopped before any sample arrived
    info = run("services.recorder", "info", str(path))
    assert info.returncode == 0 and info.stdout.startswith(f"{path}: 0 messages,"), info.stderr
    assert info.stderr == ""
    rec = load(path)
    assert rec.notes == [] and rec.goal == []
