"""The minimal URDF generated from the MJCF: content, limits read back, and freshness."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import pytest

from env.joints import ALL_JOINTS
from stages.annotate.robot_description import (
    DEFAULT_SOURCE,
    DESCRIPTION_PATH,
    default_model_xml,
    generate,
    generate_from_xml,
    main,
    read_joint_limits,
)
from stages.base import StageError

from .synthetic import write_mjcf


def test_generated_description_lists_joints_with_limits_and_parts(tmp_path) -> None:
    text = generate(write_mjcf(tmp_path / "arter.xml"), "arter.xml")
    root = ET.fromstring(text)
    assert root.tag == "robot" and root.get("name") == "arter"
    joints = {j.get("name"): j for j in root.iter("joint")}
    assert list(joints) == list(ALL_JOINTS)  # the free joint is not a robot joint
    boom = joints["boom"]
    assert boom.get("type") == "revolute" and boom.get("part") == "boom"
    assert boom.find("limit").attrib == {"lower": "-1.34", "upper": "0.44", "velocity": "0.3"}
    assert joints["telescope"].get("type") == "prismatic"
    wheel = joints["front_left_wheel"]
    assert wheel.get("type") == "continuous"
    assert wheel.find("limit").attrib == {"velocity": "4.45", "effort": "2e+04"}
    assert float(root.get("mass")) == pytest.approx(1700 + 10 * 27)
    limits = read_joint_limits_from_text(tmp_path, text)
    assert limits["dipper"].span == pytest.approx(2.2) and limits["cabin"].span is None
    assert limits["cabin"].velocity == pytest.approx(1.05)


def read_joint_limits_from_text(tmp_path, text):
    path = tmp_path / "description.urdf"
    path.write_text(text)
    return read_joint_limits(path)


def test_committed_description_is_up_to_date_with_the_model() -> None:
    """Fails when the env's model changed: rerun `python -m stages.annotate.robot_description`."""
    fresh = generate_from_xml(default_model_xml(), DEFAULT_SOURCE)
    assert DESCRIPTION_PATH.read_text(encoding="utf-8") == fresh
    assert main(["--check"]) == 0
    limits = read_joint_limits(DESCRIPTION_PATH)
    assert set(ALL_JOINTS) <= set(limits)
    assert all(limits[j].velocity for j in ALL_JOINTS)  # every joint has a speed limit


def test_check_flags_a_stale_file(tmp_path, capsys) -> None:
    mjcf = write_mjcf(tmp_path / "arter.xml")
    out = tmp_path / "description.urdf"
    assert main(["--mjcf", str(mjcf), "--out", str(out)]) == 0
    assert main(["--mjcf", str(mjcf), "--out", str(out), "--check"]) == 0
    out.write_text(out.read_text().replace('upper="0.44"', 'upper="0.5"'))
    assert main(["--mjcf", str(mjcf), "--out", str(out), "--check"]) == 1
    assert "out of date" in capsys.readouterr().err


def test_bad_model_files_are_one_line_errors(tmp_path) -> None:
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body><geom size='1'/></body></worldbody></mujoco>")
    with pytest.raises(StageError, match="has no free joint"):
        generate(bad)
    broken = tmp_path / "broken.xml"
    broken.write_text("<mujoco><worldbody><bogus/></worldbody></mujoco>")
    with pytest.raises(StageError, match="cannot compile MJCF"):
        generate(broken)
    with pytest.raises(StageError, match="cannot compile MJCF from text"):
        generate_from_xml("<mujoco><bogus/></mujoco>", "text")
    with pytest.raises(StageError, match="robot description not found"):
        read_joint_limits(tmp_path / "missing.urdf")
