"""Test helper: CLI children that hold still at a chosen progress point, in every process.

A `sitecustomize` on the child's PYTHONPATH wraps one function (in the command's process and
in each worker it spawns): at its n-th call, before or after it runs, the process writes a
marker and sleeps. A test waits for the markers, then signals: the signal lands at a point
defined by progress, on a fast or a loaded machine alike.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

SITECUSTOMIZE = """
import os
spec = os.environ.get("DRONENAV_TEST_PAUSE")
if spec:
    import importlib, time
    from pathlib import Path

    target, file, nth, when, markers = spec.split("|")
    module, _, attr = target.partition(":")
    owner = importlib.import_module(module)
    *parents, name = attr.split(".")
    for parent in parents:
        owner = getattr(owner, parent)
    original, calls = getattr(owner, name), [0]

    def pause():
        Path(markers, f"paused-{os.getpid()}").write_text("paused")
        parent = os.getppid()
        while os.getppid() == parent:  # held until signalled; gone if its test process dies
            time.sleep(0.2)
        os._exit(1)

    def wrapper(*args, **kwargs):
        hit = not file or bool(args) and Path(str(args[0])).name == file
        calls[0] += hit
        if hit and calls[0] == int(nth) and when == "before":
            pause()
        result = original(*args, **kwargs)
        if hit and calls[0] == int(nth) and when == "after":
            pause()
        return result

    setattr(owner, name, wrapper)
"""


def default_sigint() -> None:
    """preexec_fn: Ctrl-C back to its default in the child. A suite started as a background job
    inherits SIGINT ignored, and Python keeps an inherited SIG_IGN, so SIGINT would do nothing."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def cli(*args: str) -> list[str]:
    """The argv of `python -m dronenav_mj ARGS`."""
    return [sys.executable, "-m", "dronenav_mj", *args]


def start_paused(
    argv: list[str], where: Path, target: str, file: str = "", nth: int = 1, when: str = "after"
) -> tuple[subprocess.Popen, Path]:
    """Start `argv` (in its own session) so that it pauses at the `nth` call of `target`
    ("module:attr", counting only calls whose first argument names `file` if given)."""
    site, markers = where / "site", where / "markers"
    site.mkdir(parents=True, exist_ok=True)
    markers.mkdir(exist_ok=True)
    (site / "sitecustomize.py").write_text(SITECUSTOMIZE)
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(site), *filter(None, [env.get("PYTHONPATH")])])
    env["DRONENAV_TEST_PAUSE"] = "|".join([target, file, str(nth), when, str(markers)])
    proc = subprocess.Popen(
        argv,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        start_new_session=True,
        preexec_fn=default_sigint,
    )
    return proc, markers


def wait_paused(proc: subprocess.Popen, markers: Path, count: int = 1) -> None:
    """Wait until `count` processes have paused (no clock: the failsafe only ends a hung test)."""
    failsafe = time.monotonic() + 900
    while len(list(markers.glob("paused-*"))) < count:
        if proc.poll() is not None:
            raise AssertionError(f"exited {proc.returncode} before pausing: {proc.stderr.read()}")
        assert time.monotonic() < failsafe, "the child never reached its pause point"
        time.sleep(0.05)


def live_members(pgid: int) -> list[int]:
    """Processes of a process group that have not exited (zombies count as gone)."""
    live = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            live.append(int(stat.parent.name))
    return live


def stop(proc: subprocess.Popen) -> None:
    """Kill what is left of a child's session (cleanup after a failed test)."""
    for pid in live_members(proc.pid):
        try:
            os.kill(pid, 9)
        except ProcessLookupError:
            pass
    proc.wait()
    if proc.stderr:
        proc.stderr.close()
