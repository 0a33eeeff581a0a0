"""The launcher's supervisor with real child processes."""

import io
import sys
import threading

from common.waiting import wait_until
from services.launch.supervisor import Child, Supervisor


def test_prefixes_restarts_crashes_and_stops_everything():
    out = io.StringIO()
    crash = Child("crashy", [sys.executable, "-c", "import sys; print('hello'); sys.exit(3)"])
    steady = Child(
        "steady", [sys.executable, "-c", "import time\nprint('up', flush=True)\ntime.sleep(60)"]
    )
    once = Child("once", [sys.executable, "-c", "print('done')"])
    sup = Supervisor([crash, steady, once], out=out, max_backoff_s=0.5)
    stop = threading.Event()
    t = threading.Thread(target=sup.run, args=(stop,))
    t.start()
    wait_until(lambda: crash.restarts >= 2, 20, interval_s=0.1)
    stop.set()
    t.join(15)
    text = out.getvalue()
    assert crash.restarts >= 2
    assert (
        "        crashy | hello" in text
        and "crashed (exit 3)" in text
        and "restarting (restart 1)" in text
    )
    assert "        steady | up" in text and "        steady | stopped" in text
    assert once.restarts == 0 and "          once | exited (0)" in text
    assert steady.proc.poll() is not None


def test_a_child_starts_once_its_needs_are_ready_and_a_late_one_is_reported_by_name():
    out = io.StringIO()
    sleeper = [sys.executable, "-c", "import time\ntime.sleep(60)"]
    ready = {"map_store": False}
    store = Child("map_store", sleeper)
    planner = Child("planner", sleeper, needs=["map_store"])
    sup = Supervisor(
        [store, planner],
        out=out,
        ready=lambda c: ready.get(c.name, True),
        why=lambda c: "map from kinbot/site/lab/map",
        report_every_s=0.4,
    )
    stop = threading.Event()
    t = threading.Thread(target=sup.run, args=(stop,))
    t.start()
    try:
        wait_until(lambda: "map_store not ready after" in out.getvalue(), 30, interval_s=0.05)
        text = out.getvalue()
        assert "waiting for map from kinbot/site/lab/map (needed by planner)" in text, text
        # not started before its need (its process is loaded, behind its start gate)
        assert not planner.started_once and not sup.all_ready.is_set()
        ready["map_store"] = True
        assert sup.all_ready.wait(30), out.getvalue()
        assert planner.started_once and "planner ready after" in out.getvalue()
    finally:
        stop.set()
        t.join(30)
    waves = out.getvalue().splitlines()
    stopped = [line.split("|")[0].strip() for line in waves if "| stopped" in line]
    assert stopped == ["planner", "map_store"]  # reverse order: the dependent first


GATED = (
    "import time\n"
    "from common.service import wait_for_start\n"
    "print('loaded', flush=True)\n"  # a service's preload runs here, before the gate
    "if not wait_for_start():\n"
    "    raise SystemExit(print('not started', flush=True))\n"
    "print('started', flush=True)\n"
    "time.sleep(60)\n"
)


def test_a_loaded_child_passes_its_start_gate_only_once_its_needs_are_ready():
    out = io.StringIO()
    ready = {"map_store": False}
    store = Child("map_store", [sys.executable, "-c", "import time\ntime.sleep(60)"])
    planner = Child("planner", [sys.executable, "-c", GATED], needs=["map_store"])
    sup = Supervisor(
        [store, planner],
        out=out,
        ready=lambda c: ready.get(c.name, True),
        report_every_s=0.4,
    )
    stop = threading.Event()
    t = threading.Thread(target=sup.run, args=(stop,))
    t.start()
    try:
        wait_until(lambda: "planner | loaded" in out.getvalue(), 30, interval_s=0.05)
        # a report of the late need comes after the child reached its gate: still closed
        wait_until(lambda: "map_store not ready after" in out.getvalue(), 30, interval_s=0.05)
        assert "started" not in out.getvalue() and not planner.started_once
        ready["map_store"] = True
        assert wait_until(lambda: "planner | started" in out.getvalue(), 30, interval_s=0.05)
        assert planner.started_once and planner.restarts == 0
    finally:
        stop.set()
        t.join(30)
    assert "planner | stopped (0)" not in out.getvalue()  # it ran on: SIGTERM stopped it


def test_a_loaded_child_never_started_exits_cleanly_when_the_launcher_stops():
    out = io.StringIO()
    store = Child("map_store", [sys.executable, "-c", "import time\ntime.sleep(60)"])
    planner = Child("planner", [sys.executable, "-c", GATED], needs=["map_store"])
    sup = Supervisor([store, planner], out=out, ready=lambda c: c.name != "map_store")
    stop = threading.Event()
    t = threading.Thread(target=sup.run, args=(stop,))
    t.start()
    wait_until(lambda: "planner | loaded" in out.getvalue(), 30, interval_s=0.05)
    stop.set()
    t.join(30)
    text = out.getvalue()
    assert "planner | not started" in text and "planner | stopped (0)" in text, text
    assert not planner.started_once


def test_a_child_with_nice_runs_at_a_lower_priority_than_the_launcher():
    import os

    out = io.StringIO()
    show = "import os, time\nprint('prio', os.getpriority(os.PRIO_PROCESS, 0), flush=True)\ntime.sleep(60)"
    ui = Child("console", [sys.executable, "-c", show], nice=5)
    control = Child("navigator", [sys.executable, "-c", show])
    sup = Supervisor([ui, control], out=out)
    stop = threading.Event()
    t = threading.Thread(target=sup.run, args=(stop,))
    t.start()
    try:
        assert wait_until(lambda: out.getvalue().count("prio") == 2, 20, interval_s=0.1)
        base = os.getpriority(os.PRIO_PROCESS, 0)
        assert os.getpriority(os.PRIO_PROCESS, ui.proc.pid) == base + 5
        assert os.getpriority(os.PRIO_PROCESS, control.proc.pid) == base
    finally:
        stop.set()
        t.join(15)


def test_a_node_runs_one_blas_thread_unless_the_operator_sets_it(monkeypatch):
    from services.launch.bringup import node_env

    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    out = io.StringIO()
    show = "import os, numpy\nprint('threads', len(os.listdir('/proc/self/task')), flush=True)"
    node = Child("localiser", [sys.executable, "-c", show])
    sup = Supervisor([node], out=out, env=node_env())
    stop = threading.Event()
    t = threading.Thread(target=sup.run, args=(stop,))
    t.start()
    try:
        assert wait_until(lambda: "exited (0)" in out.getvalue(), 30, interval_s=0.1)
        assert "localiser | threads 1" in out.getvalue(), out.getvalue()
    finally:
        stop.set()
        t.join(15)
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")
    assert "OPENBLAS_NUM_THREADS" not in node_env()


def test_a_robot_killed_for_good_stays_down_and_the_other_robots_nodes_run_on():
    out = io.StringIO()
    sleeper = [sys.executable, "-c", "import time\nprint('up', flush=True)\ntime.sleep(60)"]
    kids = [Child(n, sleeper) for n in ("navigator@r1", "localiser@r1", "navigator@r2")]
    sup = Supervisor(kids, out=out, max_backoff_s=0.2)
    stop = threading.Event()
    t = threading.Thread(target=sup.run, args=(stop,))
    t.start()
    try:
        wait_until(lambda: all(c.proc is not None for c in kids), 20, interval_s=0.05)
        sup.kill(["navigator@r1", "localiser@r1"])
        wait_until(lambda: kids[0].done and kids[1].done, 20, interval_s=0.05)
        assert all(c.restarts == 0 and c.proc.returncode == -9 for c in kids[:2])
        assert kids[2].proc.poll() is None and not kids[2].done
    finally:
        stop.set()
        t.join(15)
    assert "navigator@r1 | exited (-9)" in out.getvalue()
    assert "restarting" not in out.getvalue()
