"""``arter sweep`` and ``arter compare`` on the test backends: children, shared stages,
resuming, bad input, broken children, protocols."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pipeline.compare import compare_sources, statistics
from pipeline.store import load_manifest
from pipeline.sweep import parse_seeds, parse_set, plan_sweep, shared_config
from pipeline.sweep_run import write_sweep
from stages.base import StageError

from .arter_test_helpers import arter, manifest_dict, write_manifest_file


def history(path: Path) -> list[str]:
    return [entry["stage"] for entry in json.loads(path.read_text()).get("history", [])]


def test_seeds_and_set_options_parse() -> None:
    assert parse_seeds("0-2,5,1") == [0, 1, 2, 5]
    option = parse_set('stages.segment.levels=[{"a": 1}, {"b": 2}],3,name')
    assert option.values == [[{"a": 1}, {"b": 2}], 3, "name"]
    with pytest.raises(StageError, match="not a seed"):
        parse_seeds("zero")
    with pytest.raises(StageError, match="expected KEY=VALUE"):
        parse_set("stages.train.steps")


def test_a_plan_has_complete_children_and_shares_the_stages_before_the_varied_one(
    tmp_path: Path,
) -> None:
    base = write_manifest_file(tmp_path)
    sets = [parse_set("stages.train.steps=10,20")]
    spec = write_sweep(
        tmp_path / "sweep", plan_sweep(base, tmp_path / "sweep", [0, 1], "train", sets)
    )
    assert list(spec.groups.values()) == [["record", "segment", "annotate", "reward"]]
    assert {c.shared for c in spec.children} == set(spec.groups)
    assert [c.name for c in spec.children] == [
        "unit-steps-10-seed0",
        "unit-steps-10-seed1",
        "unit-steps-20-seed0",
        "unit-steps-20-seed1",
    ]
    child = load_manifest(tmp_path / "sweep" / spec.children[3].manifest).manifest
    assert child.stage_config("train").steps == 20 and child.stage_seed("train") == 1
    assert child.stage_seed("record") == 7  # the stages before it keep the base's seeds
    assert child.shared_dirs == ["../shared"] and child.run_dir == "../runs/unit-steps-20-seed1"
    varied = plan_sweep(
        base, tmp_path / "s2", [0], "train", [parse_set("stages.segment.parts=2,3")]
    )
    assert list(varied.groups.values()) == [["record"]]
    assert plan_sweep(base, tmp_path / "s3", [0, 1], "manifest", []).groups == {}
    # seeds of the record stage and two segment settings: each seed's record is shared by the
    # two settings; nothing else is
    per_seed = plan_sweep(
        base, tmp_path / "s4", [0, 1], "record", [parse_set("stages.segment.parts=2,3")]
    )
    assert sorted(per_seed.groups.values()) == [["record"], ["record"]]
    assert len({c.shared for c in per_seed.children}) == 2
    # children that differ only in their runner share every stage but the last
    workers = plan_sweep(base, tmp_path / "s5", [0], "train", [parse_set("runner.workers=1,2")])
    assert list(workers.groups.values()) == [["record", "segment", "annotate", "reward"]]
    assert workers.children[0].settings == {"runner.workers": 1}
    (group,) = workers.groups
    # the shared stages run on the base manifest's runner, not the first child's
    assert shared_config(workers, group)["runner"] == manifest_dict()["runner"]


@pytest.mark.parametrize(
    ("option", "message"),
    [
        ("stages.train.stepz=1", "--set stages.train.stepz: unknown key 'stepz' in stages.train"),
        ("stages.trian.steps=1", "unknown key 'trian' in stages"),
        ("stages.train.steps=many", "stages.train.steps"),
        ("results.train.status=ok", "results are written by runs"),
    ],
)
def test_bad_set_options_stop_before_anything_runs(
    tmp_path: Path, option: str, message: str
) -> None:
    base = write_manifest_file(tmp_path)
    result = arter(
        "sweep", str(base), "--seeds", "0", "--set", option, "--out", str(tmp_path / "s")
    )
    assert result.returncode == 2 and message in result.stderr, result.stderr
    assert result.stderr.count("\n") == 1 and not (tmp_path / "s").exists()


@pytest.mark.slow
def test_a_sweep_runs_shared_stages_once_resumes_and_compares(
    tmp_path: Path, prefect_harness: str
) -> None:
    base = write_manifest_file(tmp_path)
    out = tmp_path / "sweep"
    args = ["sweep", str(base), "--seeds", "0-2", "--out", str(out)]
    plan = arter(*args, "--dry-run")
    assert plan.returncode == 0 and "3 children, 1 shared groups" in plan.stdout
    assert "record, segment, annotate, reward for 3 children" in plan.stdout
    # one child finished by hand before the sweep runs (as if an earlier sweep run got it done)
    first = out / "children" / "unit-seed0.json"
    assert arter("run", str(first), api_url=prefect_harness).returncode == 0
    run = arter(*args, api_url=prefect_harness)
    assert run.returncode == 0, run.stderr
    (group,) = json.loads((out / "sweep.json").read_text())["groups"]
    shared = out / "shared" / f"{group}.json"
    assert history(shared) == ["record", "segment", "annotate", "reward"]
    for name in ("unit-seed1", "unit-seed2"):
        assert history(out / "children" / f"{name}.json") == ["train"]  # upstream taken, not rerun
    assert history(first).count("train") == 1  # finished before: not trained again
    again = arter(*args, api_url=prefect_harness)  # a rerun continues: nothing left to do
    assert again.returncode == 0 and history(out / "children" / "unit-seed1.json") == ["train"]
    assert (out / "tree" / "pipeline" / "sweep.py").is_file()  # it ran from its own copy

    table = compare_sources([out], ["train:seed", "train:success_rate", "train:nothing"])
    seeds = next(r for r in table.rows if r.metric == "train:seed")
    assert seeds.n == 3 and seeds.values == {"0": 0.0, "1": 1.0, "2": 2.0}  # train seeds
    assert seeds.ci_low is not None and seeds.ci_low <= seeds.mean <= seeds.ci_high
    assert compare_sources([out], ["train:seed"]) == compare_sources([out], ["train:seed"])
    nothing = next(r for r in table.rows if r.metric == "train:nothing")
    assert nothing.n == 0 and len(nothing.missing) == 3 and nothing.mean is None

    (out / "children" / "unit-seed2.json").write_text("{ broken")
    table = compare_sources([out], ["train:seed"])
    assert table.rows[0].n == 2 and [p.source for p in table.problems] == ["unit-seed2"]
    shown = arter("compare", str(out), "--metric", "train:success_rate")
    assert shown.returncode == 0 and "not compared: unit-seed2" in shown.stdout


def _finished_sweep(
    base: Path, out: Path, seeds: list[int], rate: float, code: str | None = None
) -> None:
    spec = write_sweep(out, plan_sweep(base, out, seeds, "train", []))
    for child in spec.children:
        raw = json.loads((out / child.manifest).read_text())
        raw["results"] = {"train": {"status": "ok", "metrics": {"rate": rate}}}
        if code is not None:
            raw["results"]["train"]["inputs"] = {"code": code}
        (out / child.manifest).write_text(json.dumps(raw))


def test_a_configuration_whose_seeds_ran_different_code_says_which_ran_which(
    tmp_path: Path,
) -> None:
    """Two folders of one manifest's seeds are one configuration; when the code changed
    between them, the table keeps them together and names the seeds of each version."""
    from pipeline.compare import format_table

    base = write_manifest_file(tmp_path)
    _finished_sweep(base, tmp_path / "early", [0, 1], 0.75, code="a" * 64)
    _finished_sweep(base, tmp_path / "late", [2], 0.5, code="b" * 64)
    table = compare_sources([tmp_path / "early", tmp_path / "late"], ["train:rate"])
    (row,) = table.rows
    assert row.n == 3
    (mixed,) = table.code
    assert mixed.stage == "train" and mixed.versions == {"a" * 10: ["0", "1"], "b" * 10: ["2"]}
    assert "code: base: seeds 0, 1 | 2 ran different code in train" in "\n".join(
        format_table(table)
    )
    same = compare_sources([tmp_path / "early"], ["train:rate"])
    assert same.code == [] and not any(line.startswith("code:") for line in format_table(same))


def test_two_sweeps_base_arms_are_two_rows_unless_they_are_one_configuration(
    tmp_path: Path,
) -> None:
    """Every sweep's unchanged arm is ``base``: two sweeps of different manifests must not
    land in one row, where one sweep's seed would overwrite the other's; two folders of
    one manifest's seeds (0-1 and 1-2) are one configuration, seed 1 counted once."""
    base = write_manifest_file(tmp_path)
    raw = manifest_dict()
    raw["stages"]["train"]["steps"] = 99  # another configuration of the same name
    other = write_manifest_file(tmp_path, raw, "other.json")
    _finished_sweep(other, tmp_path / "old", [0, 1], 0.25)
    _finished_sweep(base, tmp_path / "new", [0, 1], 0.75)
    table = compare_sources([tmp_path / "new", tmp_path / "old"], ["train:rate"])
    rows = {r.configuration: r for r in table.rows}
    assert set(rows) == {"new: base", "old: base"}
    assert rows["new: base"].values == {"0": 0.75, "1": 0.75} and rows["old: base"].mean == 0.25
    alone = compare_sources([tmp_path / "old"], ["train:rate"])
    assert [r.configuration for r in alone.rows] == ["base"]  # one sweep: its own labels

    _finished_sweep(base, tmp_path / "more", [1, 2], 0.5)
    (row,) = compare_sources([tmp_path / "new", tmp_path / "more"], ["train:rate"]).rows
    assert row.configuration == "base" and row.values == {"0": 0.75, "1": 0.75, "2": 0.5}
    problems = compare_sources([tmp_path / "new", tmp_path / "more"], ["train:rate"]).problems
    assert [p.reason for p in problems] == ["seed 1 of base is counted from another folder"]


def test_statistics_over_seeds() -> None:
    stats = statistics([0.2, 0.4, 0.6, 0.8, 1.0])
    assert stats["mean"] == pytest.approx(0.6) and stats["iqm"] == pytest.approx(0.6)
    assert 0.2 <= stats["ci_low"] < 0.6 < stats["ci_high"] <= 1.0
    assert statistics([0.5, 0.5])["ci_low"] == 0.5 and statistics([0.5])["ci_low"] is None
    assert statistics([])["mean"] is None


def test_results_of_different_protocols_are_not_compared(tmp_path: Path, monkeypatch) -> None:
    from stages import protocol

    other = protocol.PROTOCOLS["stepping-v1"].model_copy(update={"name": "other"})
    monkeypatch.setitem(protocol.PROTOCOLS, "other", other)
    done = {"status": "ok", "metrics": {"rate": 0.5}}
    a = write_manifest_file(tmp_path, manifest_dict(results={"train": done}), "a.json")
    b = write_manifest_file(
        tmp_path, manifest_dict(protocol="other", results={"train": done}), "b.json"
    )
    assert compare_sources([a], ["train:rate"]).rows[0].n == 1
    with pytest.raises(StageError, match="different evaluation protocols"):
        compare_sources([a, b], ["train:rate"])


def test_a_runs_own_metrics_and_its_reevaluation_share_a_table_but_protocols_do_not() -> None:
    from pipeline.compare import _refuse_mixed_protocols

    evaluated, own = {"stepping-v1@922b"}, {"stepping-v1 (stage metrics)"}
    same_run = {"task_success.chain": evaluated, "train:wall_s.total": own}
    _refuse_mixed_protocols(same_run)  # one protocol, measured two ways: one table
    with pytest.raises(StageError, match="different evaluation protocols"):
        _refuse_mixed_protocols({"task_success.chain": {"stepping-v1@922b", "stepping-v1@0aa1"}})
    with pytest.raises(StageError, match="other"):
        _refuse_mixed_protocols({"task_success.chain": evaluated, "x": {"other (stage metrics)"}})
