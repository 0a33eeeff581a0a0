"""The launcher's supervisor with real child processes."""

import io
import sys
import threading
import time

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
    deadline = time.monotonic() + 20
    while crash.restarts < 2 and time.monotonic() < deadline:
        time.sleep(0.1)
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
