"""Fixtures shared by the whole test run.

``prefect_harness`` starts one ``prefect_test_harness`` (a temporary Prefect server and
database) for the entire session, because each harness start costs seconds; tests that run
flows request it. It also exports ``PREFECT_API_URL`` so worker processes (process pool,
Dask) and ``arter`` subprocesses started by tests use the same server instead of starting
their own. MuJoCo renders headless with EGL unless told otherwise.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
# the Prefect database template (pipeline.server) goes to a cache of this test run only
os.environ["ARTER_CACHE_DIR"] = tempfile.mkdtemp(prefix="arter-test-cache-")


@pytest.fixture(scope="session")
def prefect_harness() -> Iterator[str]:
    """The API URL of the session's Prefect test server."""
    from prefect.settings import PREFECT_API_URL
    from prefect.testing.utilities import prefect_test_harness

    previous = os.environ.get("PREFECT_API_URL")
    with prefect_test_harness(server_startup_timeout=120):
        url = str(PREFECT_API_URL.value())
        os.environ["PREFECT_API_URL"] = url
        try:
            yield url
        finally:
            if previous is None:
                os.environ.pop("PREFECT_API_URL", None)
            else:
                os.environ["PREFECT_API_URL"] = previous
