"""Fixtures of the annotate tests: a robot description generated from a synthetic MJCF."""

from __future__ import annotations

from pathlib import Path

import pytest

from stages.annotate.robot_description import generate

from .synthetic import write_mjcf


@pytest.fixture(scope="session")
def synthetic_description(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("robot")
    path = folder / "robot_description.urdf"
    path.write_text(generate(write_mjcf(folder / "arter.xml")), encoding="utf-8")
    return path
