"""Manifests written before the typed payloads (schema_version 1) still read, and bad payloads
are refused with their JSON path.

The fixture is a real finished manifest (record to train, one demo, tiny budgets) written by
the code at commit c1ffb16, the last one with free-dict node payloads.
"""

from __future__ import annotations

import copy
import gzip
import json
from pathlib import Path
from typing import Any

import pytest

from pipeline.errors import ManifestError
from pipeline.manifest import SCHEMA_VERSION
from pipeline.migrations import v1_to_v2
from pipeline.store import load_manifest
from stages.types import Annotation, KinematicSummary, NodeReward, OptionResult

from .arter_test_helpers import arter

FIXTURE = Path(__file__).parent / "data" / "manifest_v1_c1ffb16.json.gz"


def v1_manifest() -> dict[str, Any]:
    return json.loads(gzip.decompress(FIXTURE.read_bytes()))


def write(tmp_path: Path, raw: dict[str, Any], name: str = "manifest.json") -> Path:
    path = tmp_path / name
    path.write_text(json.dumps(raw, indent=1))
    return path


def nodes(tree: dict[str, Any]) -> list[dict[str, Any]]:
    out, todo = [], [tree]
    while todo:
        node = todo.pop()
        out.append(node)
        todo.extend(node.get("children") or [])
    return out


def test_a_v1_manifest_reads_as_typed_payloads_and_round_trips(tmp_path: Path) -> None:
    raw = v1_manifest()
    assert raw["schema_version"] == 1
    loaded = load_manifest(write(tmp_path, raw))
    assert loaded.raw["schema_version"] == SCHEMA_VERSION == 3
    results = loaded.manifest.results
    tree = results.segment.data.demos["demo_000"].tree
    annotated = [n for n in tree.walk() if n.annotation is not None]
    assert len(annotated) == len(list(tree.walk())) > 10
    assert all(isinstance(n.annotation, Annotation) for n in annotated)
    assert all(isinstance(n.annotation.kinematics, KinematicSummary) for n in annotated)
    leaves = tree.leaves()
    assert all(isinstance(leaf.reward, NodeReward) for leaf in leaves)
    assert all(isinstance(leaf.option, OptionResult) for leaf in leaves)
    trained = [leaf.option for leaf in leaves if leaf.option.trained]
    assert trained and all(o.policy and o.policy.endswith(".zip") for o in trained)
    assert results.record.data.demos[0].ground_truth is not None
    assert results.train.data.demo_id == "demo_000"

    # what the typed models hold is what the file held (migrated), field for field
    migrated = v1_to_v2(raw)
    for stage in ("record", "segment", "annotate", "reward", "train"):
        typed = results.get(stage).model_dump(mode="json", exclude_unset=True)
        stored = migrated["results"][stage]
        assert typed.keys() == stored.keys(), stage
        for key in typed.keys() - {"started", "finished"}:  # datetimes: same instant, new text
            assert typed[key] == stored[key], (stage, key)
    old_nodes = nodes(migrated["results"]["segment"]["data"]["demos"]["demo_000"]["tree"])
    assert len(old_nodes) == len(list(tree.walk()))
    by_id = {n.id: n for n in tree.walk()}
    for old in old_nodes:
        for field in ("annotation", "reward", "option"):
            payload = getattr(by_id[old["id"]], field)
            dumped = (
                None if payload is None else payload.model_dump(mode="json", exclude_unset=True)
            )
            assert dumped == old.get(field), (old["id"], field)


def test_the_v1_migration_renames_kinematics_and_groups_the_model_answer() -> None:
    raw = v1_manifest()
    tree = raw["results"]["segment"]["data"]["demos"]["demo_000"]["tree"]
    kinematic = tree["annotation"]
    assert "record" in kinematic and "shovel_contact" in kinematic["record"]
    # what the transformers backend wrote at c1ffb16 (stages/annotate/vlm.py), on one node
    vlm = {
        "backend": "transformers",
        "version": "1",
        "model": "SmolVLM",
        "model_type": "idefics3",
        "prompt_sha256": "ab" * 8,
        "prompt_chars": 1200,
        "frames": 4,
        "generation": {"max_new_tokens": 16, "do_sample": False, "temperature": None},
        "log_summary": "The robot stays in place.",
        "raw": "  The robot  moves. ",
        "text": "The robot moves.",
        "parts": [],
        "seconds": 0.5,
        "clip_window_s": [0.0, 1.0],
        "video_speedup": 4.0,
    }
    tree["children"][0]["annotation"] = vlm
    out = v1_to_v2(raw)
    new_tree = out["results"]["segment"]["data"]["demos"]["demo_000"]["tree"]
    assert "record" not in new_tree["annotation"]
    assert "shovel_contact" not in new_tree["annotation"]["kinematics"]
    answer = Annotation.model_validate(new_tree["children"][0]["annotation"])
    assert answer.model_answer is not None and answer.model_answer.model == "SmolVLM"
    assert answer.text == "The robot moves." and answer.kinematics is None
    assert raw["results"]["segment"]["data"]["demos"]["demo_000"]["tree"]["annotation"] == (
        kinematic
    )  # the migration works on a copy


def mutate(raw: dict[str, Any], change) -> dict[str, Any]:
    raw = copy.deepcopy(raw)
    change(raw["results"]["segment"]["data"]["demos"]["demo_000"]["tree"], raw)
    return raw


BAD_PAYLOADS = {
    "unknown annotation key": (
        lambda tree, raw: tree["annotation"].update(txet="typo"),
        "results.segment.data.demos.demo_000.tree.annotation.txet",
        "unknown key",
    ),
    "mistyped reward value": (
        lambda tree, raw: tree["children"][0]["children"][0]["reward"].update(step_limit="ten"),
        "results.segment.data.demos.demo_000.tree.children[0].children[0].reward.step_limit",
        "integer",
    ),
    "unknown validation key": (
        lambda tree, raw: tree["children"][0]["children"][0]["reward"]["validation"].update(
            pased=True
        ),
        "results.segment.data.demos.demo_000.tree.children[0].children[0].reward.validation.pased",
        "unknown key",
    ),
    "escaping plot path": (
        lambda tree, raw: raw["results"]["segment"]["artifacts"].update(
            plot_demo_000="../../../../../etc/passwd"
        ),
        "results.segment.artifacts.plot_demo_000",
        "escapes the run folder",
    ),
    "absolute policy path": (
        lambda tree, raw: tree["children"][0]["children"][0]["option"].update(policy="/etc/passwd"),
        "results.segment.data.demos.demo_000.tree.children[0].children[0].option.policy",
        "absolute path",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_PAYLOADS))
def test_bad_node_payloads_and_paths_name_their_json_path(tmp_path: Path, case: str) -> None:
    change, where, message = BAD_PAYLOADS[case]
    path = write(tmp_path, mutate(v1_manifest(), change))
    with pytest.raises(ManifestError) as error:
        load_manifest(path)
    assert any(p == where and message in m for p, m in error.value.problems), error.value.problems


@pytest.mark.slow
def test_arter_validate_refuses_bad_payloads_and_leaves_the_file_unchanged(tmp_path: Path) -> None:
    paths = []
    for i, case in enumerate(sorted(BAD_PAYLOADS)):
        change, _, _ = BAD_PAYLOADS[case]
        paths.append(write(tmp_path, mutate(v1_manifest(), change), f"bad_{i}.json"))
    before = [p.read_bytes() for p in paths]
    result = arter("validate", *map(str, paths))
    assert result.returncode == 2 and "Traceback" not in result.stderr
    for path, (case, content) in zip(
        paths, zip(sorted(BAD_PAYLOADS), before, strict=True), strict=True
    ):
        where = BAD_PAYLOADS[case][1]
        assert f"{path}: {where}: " in result.stderr, (case, result.stderr)
        assert path.read_bytes() == content
    good = arter("validate", str(write(tmp_path, v1_manifest(), "good.json")))
    assert good.returncode == 0, good.stderr


def _shipped_v2(env: dict[str, Any]) -> dict[str, Any]:
    """manifests/stepping.json as it was at schema_version 2, with this env section."""
    raw = json.loads((Path(__file__).parents[2] / "manifests" / "stepping.json").read_text())
    raw.update(schema_version=2, env=env)
    raw.pop("$schema", None)
    return raw


@pytest.mark.parametrize(
    ("env", "physics_dt"),
    [
        ({"goal_x": 20.0, "control_dt": 0.2, "physics_dt": 0.005}, 0.005),
        ({"goal_x": 20.0}, 0.005),  # the v2 default timestep
        ({"physics_dt": 0.0025}, 0.0025),
    ],
)
def test_a_v2_manifest_keeps_the_reference_physics(
    tmp_path: Path, env: dict[str, Any], physics_dt: float
) -> None:
    from env.config import EnvConfig
    from env.physics import REFERENCE_PHYSICS

    loaded = load_manifest(write(tmp_path, _shipped_v2(env)))
    assert loaded.raw["schema_version"] == SCHEMA_VERSION == 3
    migrated = loaded.manifest.env
    assert migrated.physics_dt == physics_dt
    assert migrated.physics == REFERENCE_PHYSICS
    assert migrated.physics != EnvConfig().physics  # not the new default
    assert loaded.raw["env"]["physics"] == REFERENCE_PHYSICS.model_dump(mode="json")


def test_a_v2_manifest_without_an_env_section_gets_the_reference_physics(tmp_path: Path) -> None:
    from env.physics import REFERENCE_PHYSICS

    raw = _shipped_v2({})
    del raw["env"]
    env = load_manifest(write(tmp_path, raw)).manifest.env
    assert env.physics_dt == 0.005 and env.physics == REFERENCE_PHYSICS


def test_the_shipped_manifests_use_the_default_physics() -> None:
    from env.config import EnvConfig

    folder = Path(__file__).parents[2] / "manifests"
    shipped = [folder / "stepping.json", folder / "stepping-full.json"]
    shipped += sorted((folder / "experiments").glob("*.json"))
    assert len(shipped) >= 3
    for path in shipped:
        name = path.name
        env = load_manifest(path).manifest.env
        if name == "reference_physics.json":
            # the comparison's other side: the earlier physics, on purpose
            assert env.physics_dt == 0.005, name
            assert env.physics.contact_pruning is False, name
            continue
        assert env.physics_dt == EnvConfig().physics_dt == 0.01, name
        assert env.physics == EnvConfig().physics, name


def test_the_reference_physics_experiment_is_stepping_json_on_the_earlier_physics() -> None:
    """Its quality comparison is paired: everything but the env's physics is the default
    job's, so a change to ``stepping.json``'s stages must be made there too."""
    folder = Path(__file__).parents[2] / "manifests"
    reference = load_manifest(folder / "experiments" / "reference_physics.json").manifest
    default = load_manifest(folder / "stepping.json").manifest
    assert reference.stages == default.stages
    assert reference.runner == default.runner
    physics = {"physics_dt", "physics"}
    assert reference.env.model_dump(exclude=physics) == default.env.model_dump(exclude=physics)
    assert reference.env.physics != default.env.physics


def test_the_full_flat_ppo_experiment_is_stepping_full_json_with_a_flat_learner() -> None:
    """``stepping-full.json`` leaves its flat baseline to this experiment, which must train on
    the same env, the same demonstrations and the same budget the options used there."""
    folder = Path(__file__).parents[2] / "manifests"
    flat = load_manifest(folder / "experiments" / "rl_vs_hrl_full_ppo.json").manifest
    full = load_manifest(folder / "stepping-full.json").manifest
    assert full.stages.train.baseline.enabled is False
    assert flat.env == full.env and flat.runner == full.runner
    assert flat.stages.record == full.stages.record and flat.stages.reward == full.stages.reward
    assert flat.stages.train.backend == "ppo"
    assert flat.stages.train.evaluation.episodes == full.stages.train.evaluation.episodes
    # at least the options' env steps on stepping-full.json, measured (README, experiment a)
    assert flat.stages.train.total_timesteps >= 525_406
