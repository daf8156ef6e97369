"""Helper processes end with the process that started them (pipeline.orphans)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time

import pytest

from pipeline.orphans import watch_parent

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux prctl")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as stat:  # a zombie has exited: it only waits for reaping
        return stat.read().split(")")[-1].split()[0] != "Z"


def _wait_gone(pid: int, timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if not _alive(pid):
            return True
        time.sleep(0.1)
    return False


def _orphan_after_parent_killed(script: str, folder=None) -> int:
    """Run ``script`` (it prints a child's pid, then SIGKILLs itself); the child's pid."""
    if folder is None:
        command = [sys.executable, "-c", textwrap.dedent(script)]
    else:  # a file: spawned workers import their target from it
        path = folder / "parent.py"
        path.write_text(textwrap.dedent(script))
        command = [sys.executable, str(path)]
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    env = {**os.environ, "PYTHONPATH": root}
    proc = subprocess.run(
        command,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == -9, proc.stderr
    return int(proc.stdout.split()[-1])


def test_a_server_child_dies_when_its_parent_is_killed() -> None:
    pid = _orphan_after_parent_killed(
        """
        import os, signal, subprocess, time
        from subprocess import DEVNULL
        from pipeline.orphans import die_with_parent
        guarded = subprocess.Popen(
            ["sleep", "60"], preexec_fn=die_with_parent, stdout=DEVNULL, stderr=DEVNULL
        )
        print(guarded.pid, flush=True)
        time.sleep(0.3)
        os.kill(os.getpid(), signal.SIGKILL)
        """
    )
    assert _wait_gone(pid)


def test_an_unguarded_child_would_have_survived() -> None:
    """The guard is what ends the child: without it, the same child is orphaned."""
    pid = _orphan_after_parent_killed(
        """
        import os, signal, subprocess, time
        from subprocess import DEVNULL
        unguarded = subprocess.Popen(["sleep", "60"], stdout=DEVNULL, stderr=DEVNULL)
        print(unguarded.pid, flush=True)
        time.sleep(0.3)
        os.kill(os.getpid(), signal.SIGKILL)
        """
    )
    try:
        assert not _wait_gone(pid, timeout_s=2.0)
    finally:
        os.kill(pid, 9)


def test_a_spawned_worker_exits_once_its_parent_is_gone(tmp_path) -> None:
    pid = _orphan_after_parent_killed(
        """
        import multiprocessing, os, signal, time
        from pipeline.orphans import watch_parent

        def work(ready):
            assert watch_parent(poll_s=0.2)
            ready.set()
            time.sleep(60)

        if __name__ == "__main__":
            ctx = multiprocessing.get_context("spawn")
            ready = ctx.Event()
            worker = ctx.Process(target=work, args=(ready,))
            worker.start()
            assert ready.wait(30), "the worker did not start its watch"
            print(worker.pid, flush=True)
            os.kill(os.getpid(), signal.SIGKILL)
        """,
        tmp_path,
    )
    assert _wait_gone(pid)


def test_the_watch_never_runs_in_a_main_process() -> None:
    assert watch_parent() is False
