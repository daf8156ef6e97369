"""One local Prefect server for the duration of an ``arter run``.

Without ``PREFECT_API_URL`` every Prefect process starts its own temporary server, and
process or Dask workers then each start one on the same SQLite file (slow, and they
contend for it). ``arter run`` therefore starts a single ``prefect server start`` on
loopback, waits for ``/api/health`` and exports ``PREFECT_API_URL`` so that the flow and
every worker it spawns use it. Its ``PREFECT_HOME`` is ``<run_dir>/.prefect`` when given
(the database persists: later starts skip its creation, and the flow runs recorded in the
manifest stay browsable with ``PREFECT_HOME=<run_dir>/.prefect prefect server start``),
else a temporary folder removed at the end. When ``PREFECT_API_URL`` is already set, that
server is used and nothing is started (unless ``reuse_existing`` is false, as for
``arter ui``, which must serve the run's own database).

Without ``ui`` the server serves the API only, and ``PREFECT_UI_URL`` is exported empty:
Prefect logs "View at <UI URL>/runs/flow-run/<id>" for every flow run whenever it knows a UI
URL, and it derives one from ``PREFECT_API_URL`` unless ``PREFECT_UI_URL`` is set
(``ui_url`` in https://docs.prefect.io/v3/api-ref/settings-ref; ``url_for`` in
``prefect/utilities/urls.py`` returns no URL for an empty one), so a run without a UI prints
no link that would be dead. With ``ui`` the UI is served too, pointed at this server's API
(``PREFECT_SERVER_UI_API_URL``; by default it would call port 4200), and the links work while
the server is up: ``arter run --ui`` and ``arter ui`` keep it up until Ctrl-C
(:meth:`LocalPrefectServer.serve_until_interrupted`).

The server takes 10-20 s to answer on a 2-core machine (longer on a fresh database), mostly
on one core. ``while_starting`` runs the caller's own start-up work (``arter run`` imports
Prefect's client and the flows, about 4 s) in that time: the server's URL is exported as soon
as its process is started, so what the caller imports then already reads it.

A fresh database costs the server its migrations (about 6 s more than an existing one here).
The first fresh start therefore keeps a copy of its migrated, still empty database as a
template (``<cache>/prefect-<version>.db``; the cache is ``$ARTER_CACHE_DIR``, else
``$XDG_CACHE_HOME/arter``, else ``~/.cache/arter``), and later fresh homes start from a copy
of it. It is keyed by Prefect's version, whose migrations it holds, and skipped when the
database is not the default SQLite file in ``PREFECT_HOME``.
"""

from __future__ import annotations

import importlib.metadata
import os
import shutil
import signal
import socket
import sqlite3
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import Self

from pipeline.orphans import die_with_parent
from stages.base import StageError

STARTUP_TIMEOUT_S = 90.0


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def api_healthy(api_url: str, timeout: float = 2.0) -> bool:
    try:
        with urllib.request.urlopen(api_url.rstrip("/") + "/health", timeout=timeout) as reply:
            return reply.status == 200
    except (urllib.error.URLError, OSError, ValueError):
        return False


#: Settings that move the server's database away from ``PREFECT_HOME/prefect.db``.
DATABASE_URL_SETTINGS = (
    "PREFECT_SERVER_DATABASE_CONNECTION_URL",
    "PREFECT_API_DATABASE_CONNECTION_URL",
)
DATABASE_FILE = "prefect.db"


def database_template() -> Path | None:
    """Where the migrated empty database of this Prefect version is kept, or None when the
    server's database is configured elsewhere."""
    if any(os.environ.get(name) for name in DATABASE_URL_SETTINGS):
        return None
    cache = os.environ.get("ARTER_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"),
        "arter",
    )
    return Path(cache) / f"prefect-{importlib.metadata.version('prefect')}.db"


def _start_from_template(home: Path, template: Path | None) -> bool:
    """Copy the template into a home that has no database yet; True when it did."""
    target = home / DATABASE_FILE
    if template is None or target.exists() or not template.is_file():
        return False
    try:
        partial = target.with_suffix(".db.partial")
        shutil.copyfile(template, partial)
        partial.replace(target)
    except OSError:
        return False
    return True


def _keep_as_template(database: Path, template: Path) -> None:
    """Snapshot a just-migrated database as the template (atomically; best effort: the
    template only saves time, so a read-only cache or a locked file leaves things as they
    were)."""
    try:
        template.parent.mkdir(parents=True, exist_ok=True)
        partial = template.with_name(f"{template.name}.{os.getpid()}.partial")
        source = sqlite3.connect(database)
        try:
            copy = sqlite3.connect(partial)
            try:
                source.backup(copy)  # consistent even while the server holds the file
            finally:
                copy.close()
        finally:
            source.close()
        partial.replace(template)
    except (OSError, sqlite3.Error):
        return


class LocalPrefectServer:
    """Context manager: a loopback Prefect server unless PREFECT_API_URL is already set."""

    def __init__(
        self,
        home: Path | None = None,
        timeout_s: float = STARTUP_TIMEOUT_S,
        ui: bool = False,
        port: int | None = None,
        reuse_existing: bool = True,
        while_starting: Callable[[], object] | None = None,
    ) -> None:
        self.timeout_s = timeout_s
        self.persistent_home = home
        self.ui = ui
        self.port = port
        self.reuse_existing = reuse_existing
        self.while_starting = while_starting
        self.api_url: str | None = None
        self.ui_url: str | None = None
        self.started = False
        self.from_template = False  # the database was copied from the migrated template
        self.startup_s = 0.0
        self._process: subprocess.Popen[bytes] | None = None
        self._home: Path | None = None
        self._log: Path | None = None
        self._saved_env: dict[str, str | None] = {}

    def __enter__(self) -> Self:
        existing = os.environ.get("PREFECT_API_URL")
        if existing and self.reuse_existing:
            self.api_url = existing
            self.ui_url = os.environ.get("PREFECT_UI_URL") or existing.removesuffix("/api")
            if self.while_starting is not None:
                self.while_starting()
            return self
        began = time.perf_counter()
        if self.persistent_home is not None:
            self.persistent_home.mkdir(parents=True, exist_ok=True)
            self._home = self.persistent_home
        else:
            self._home = Path(tempfile.mkdtemp(prefix="arter-prefect-"))
        self._log = self._home / "server.log"
        template = database_template()
        fresh = not (self._home / DATABASE_FILE).exists()
        self.from_template = fresh and _start_from_template(self._home, template)
        port = self.port or free_port()
        api_url = f"http://127.0.0.1:{port}/api"
        ui = "true" if self.ui else "false"
        env = {
            **os.environ,
            "PREFECT_HOME": str(self._home),
            "PREFECT_SERVER_ANALYTICS_ENABLED": "false",
            "PREFECT_UI_ENABLED": ui,
            "PREFECT_SERVER_UI_ENABLED": ui,
            "PREFECT_SERVER_UI_API_URL": api_url,
        }
        env.pop("PREFECT_API_URL", None)  # the server's own settings must not name another
        with open(self._log, "wb") as log:
            self._process = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "prefect",
                    "server",
                    "start",
                    "--host",
                    "127.0.0.1",
                    "--port",
                    str(port),
                ],
                env=env,
                stdout=log,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                preexec_fn=die_with_parent,  # noqa: PLW1509 (only a prctl call)
            )
        ui_url = f"http://127.0.0.1:{port}" if self.ui else None
        self._export("PREFECT_API_URL", api_url)
        self._export("PREFECT_UI_URL", ui_url or "")  # "": Prefect prints no links
        try:
            if self.while_starting is not None:
                self.while_starting()
            self._wait_healthy(api_url)
        except BaseException:
            self._restore_env()
            self._cleanup()
            raise
        if fresh and not self.from_template and template is not None:
            # healthy means migrated; no flow has run on it yet
            _keep_as_template(self._home / DATABASE_FILE, template)
        self.api_url = api_url
        self.ui_url = ui_url
        self.started = True
        self.startup_s = time.perf_counter() - began
        return self

    def _wait_healthy(self, api_url: str) -> None:
        assert self._process is not None and self._log is not None
        deadline = time.monotonic() + self.timeout_s
        while not api_healthy(api_url):
            if self._process.poll() is not None:
                tail = self._log.read_text(errors="replace").strip().splitlines()[-1:] or [""]
                raise StageError(f"the Prefect server exited at start-up: {tail[0]}")
            if time.monotonic() > deadline:
                raise StageError(
                    f"the Prefect server did not answer within {self.timeout_s:.0f}"
                    " s; set PREFECT_API_URL to use a running one"
                )
            time.sleep(0.2)

    def _export(self, name: str, value: str) -> None:
        """Set an environment variable for this server's lifetime (restored at exit)."""
        self._saved_env.setdefault(name, os.environ.get(name))
        os.environ[name] = value

    def serve_until_interrupted(self, poll_s: float = 0.5) -> bool:
        """Block until Ctrl-C or SIGTERM (True) or until the server ends by itself (False).

        Both signals are handled here explicitly: SIGTERM so that ``kill`` stops the server
        too instead of leaving it orphaned, SIGINT because a process started in the
        background inherits it ignored.
        """

        def interrupt(signum: int, frame: object) -> None:
            raise KeyboardInterrupt

        previous = {sig: signal.signal(sig, interrupt) for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            while self._process is not None and self._process.poll() is None:
                time.sleep(poll_s)
        except KeyboardInterrupt:
            return True
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
        return False

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._restore_env()
        self._cleanup()

    def _restore_env(self) -> None:
        for name, value in self._saved_env.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
        self._saved_env = {}

    def _cleanup(self) -> None:
        if self._process is not None and self._process.poll() is None:
            self._process.terminate()
            try:
                self._process.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self._process.kill()
                self._process.wait()
        self._process = None
        if self._home is not None and self.persistent_home is None:
            shutil.rmtree(self._home, ignore_errors=True)
        self._home = None
