"""The run's own Prefect server, and a run killed in the middle of a stage."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pipeline.execute import run_stage
from pipeline.fingerprint import stage_states
from pipeline.server import LocalPrefectServer, api_healthy, database_template
from pipeline.store import load_manifest

from .arter_test_helpers import REPO, manifest_dict, subprocess_env, write_manifest_file


@pytest.mark.slow
def test_local_server_starts_on_loopback_and_stops(monkeypatch, tmp_path: Path) -> None:
    monkeypatch.delenv("PREFECT_API_URL", raising=False)
    home = tmp_path / "run" / ".prefect"
    with LocalPrefectServer(home=home) as server:
        assert server.started and server.api_url is not None
        assert server.api_url.startswith("http://127.0.0.1:")
        assert os.environ["PREFECT_API_URL"] == server.api_url
        # a generous timeout: on a loaded 2-core machine the health reply took over 2 s
        assert api_healthy(server.api_url, timeout=15.0)
        process = server._process
    assert "PREFECT_API_URL" not in os.environ
    assert process is not None and process.poll() is not None
    assert not api_healthy(server.api_url, timeout=1.0)
    assert (home / "server.log").is_file()
    assert list(home.glob("*.db"))  # the run's database persists in the run folder


@pytest.mark.slow
def test_a_fresh_home_starts_from_the_migrated_template(monkeypatch, tmp_path: Path) -> None:
    monkeypatch.delenv("PREFECT_API_URL", raising=False)
    monkeypatch.setenv("ARTER_CACHE_DIR", str(tmp_path / "cache"))
    template = database_template()
    assert template is not None and template.parent == tmp_path / "cache"
    with LocalPrefectServer(home=tmp_path / "first") as first:
        assert not first.from_template
    assert template.is_file()  # kept from the first fresh start
    with LocalPrefectServer(home=tmp_path / "second") as second:
        assert second.from_template and api_healthy(second.api_url or "", timeout=15.0)
    with LocalPrefectServer(home=tmp_path / "second") as again:
        assert not again.from_template  # an existing database is never replaced
    monkeypatch.setenv("PREFECT_SERVER_DATABASE_CONNECTION_URL", "postgresql+asyncpg://x/y")
    assert database_template() is None


@pytest.mark.slow
def test_start_up_work_runs_while_the_server_starts_and_sees_its_url(
    monkeypatch, tmp_path: Path
) -> None:
    monkeypatch.delenv("PREFECT_API_URL", raising=False)
    seen: list[tuple[str, bool]] = []

    def work() -> None:
        url = os.environ["PREFECT_API_URL"]
        seen.append((url, api_healthy(url, timeout=0.5)))

    with LocalPrefectServer(home=tmp_path / "h", while_starting=work) as server:
        assert seen == [(server.api_url, False)]  # the URL is set before the server answers
        assert api_healthy(server.api_url, timeout=15.0)


def test_failed_start_up_work_stops_the_server_and_restores_the_environment(
    monkeypatch, tmp_path: Path
) -> None:
    monkeypatch.delenv("PREFECT_API_URL", raising=False)
    monkeypatch.delenv("PREFECT_UI_URL", raising=False)

    def broken() -> None:
        raise RuntimeError("import failed")

    server = LocalPrefectServer(home=tmp_path / "h", while_starting=broken)
    with pytest.raises(RuntimeError, match="import failed"), server:
        pass
    assert "PREFECT_API_URL" not in os.environ and "PREFECT_UI_URL" not in os.environ
    assert server._process is None and not server.started


def test_existing_api_url_is_used_and_nothing_started(monkeypatch) -> None:
    monkeypatch.setenv("PREFECT_API_URL", "http://127.0.0.1:9/api")
    with LocalPrefectServer() as server:
        assert not server.started and server.api_url == "http://127.0.0.1:9/api"
    assert os.environ["PREFECT_API_URL"] == "http://127.0.0.1:9/api"


def test_run_killed_mid_stage_leaves_a_valid_manifest_and_reruns(tmp_path: Path) -> None:
    raw = manifest_dict()
    raw["stages"]["segment"]["sleep_s"] = 30.0
    path = write_manifest_file(tmp_path, raw)
    run_stage(path, "record", log=lambda _: None)
    code = (
        "import sys, tests.pipeline.arter_test_backends; from pipeline.execute import run_stage; "
        "run_stage(sys.argv[1], 'segment')"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", code, str(path)],
        env=subprocess_env(),
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 60
        while (json.loads(path.read_text()).get("results", {}).get("segment") or {}).get(
            "status"
        ) != "running":
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.1)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    loaded = load_manifest(path)
    states = {s.stage: s.state for s in stage_states(loaded.manifest, loaded.manifest_dir)}
    assert states["record"] == "up to date" and states["segment"] == "running"
    assert [h.stage for h in loaded.manifest.history] == ["record"]
    edited = json.loads(path.read_text())
    edited["stages"]["segment"]["sleep_s"] = 0.0
    path.write_text(json.dumps(edited))
    assert run_stage(path, "segment", log=lambda _: None).status == "ok"
    assert [h.stage for h in load_manifest(path).manifest.history] == ["record", "segment"]
