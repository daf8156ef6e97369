"""The exported JSON Schema is current, and every shipped manifest validates."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline.store import load_manifest

from .arter_test_helpers import REPO

MANIFESTS = sorted((REPO / "manifests").glob("*.json"))


def _plain_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("ARTER_PLUGINS", "PYTHONPATH")}
    return env


def test_schema_file_matches_arter_schema() -> None:
    """Fails when manifests/schema.json is stale: regenerate with `make schema`."""
    result = subprocess.run(
        [sys.executable, "-m", "pipeline", "schema"],
        capture_output=True,
        text=True,
        env=_plain_env(),
        cwd=REPO,
        timeout=120,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout) == json.loads(
        (REPO / "manifests" / "schema.json").read_text()
    ), "run `make schema`"


def test_schema_describes_the_manifest() -> None:
    schema = json.loads((REPO / "manifests" / "schema.json").read_text())
    assert schema["additionalProperties"] is False
    assert {
        "$schema",
        "schema_version",
        "name",
        "seed",
        "run_dir",
        "env",
        "runner",
        "stages",
        "results",
        "history",
    } <= set(schema["properties"])


@pytest.mark.parametrize(
    "path", [p for p in MANIFESTS if p.name != "schema.json"], ids=lambda p: p.name
)
def test_every_shipped_manifest_validates(path: Path) -> None:
    loaded = load_manifest(path)
    assert loaded.manifest.name
    assert loaded.raw.get("$schema") == "schema.json"


EXPERIMENTS = sorted((REPO / "manifests" / "experiments").glob("*.json"))


@pytest.mark.parametrize(
    "path", [p for p in MANIFESTS + EXPERIMENTS if p.name != "schema.json"], ids=lambda p: p.name
)
def test_every_shipped_manifest_configures_what_its_stages_need(path: Path) -> None:
    """A stage whose upstream stage is not configured could never run (the HIRO and
    Option-Critic experiments once had only record and train)."""
    from pipeline.fingerprint import UPSTREAM

    manifest = load_manifest(path).manifest
    configured = {s for s in UPSTREAM if manifest.stage_config(s) is not None}
    for stage in configured:
        missing = [u for u in UPSTREAM[stage] if u not in configured]
        assert not missing, f"{path.name}: stages.{stage} needs stages {missing}"
