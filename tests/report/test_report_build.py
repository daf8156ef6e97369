"""`arter report`: what the page holds, relative links only, missing stages and files noted."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline.execute import run_stage
from pipeline.report.build import build_report, cell
from pipeline.report.view import Comparison, ComparisonRow
from pipeline.store import load_manifest
from stages import STAGE_ORDER
from tests.pipeline.arter_test_helpers import (
    REPO,
    manifest_dict,
    subprocess_env,
    write_manifest_file,
)

LINK = re.compile(r'(?:src|href)="([^"]*)"')


def finished_test_run(folder: Path) -> Path:
    """Every stage of the test backends (no Prefect): trees, rewards, metrics, no media."""
    path = write_manifest_file(folder, manifest_dict(name="unit-report"))
    for stage in STAGE_ORDER:
        assert run_stage(path, stage, log=lambda _line: None).status == "ok"
    return path


def links(html: str) -> list[str]:
    return LINK.findall(html)


def test_cells_are_short_and_readable() -> None:
    assert [cell(v) for v in (None, True, False, 1.0, 0.8571428, -0.00041, 12345.6, 7, "x")] == [
        "–", "✓", "✗", "1", "0.8571", "-0.00041", "12346", "7", "x"
    ]  # fmt: skip


def test_a_manifest_without_results_renders_and_says_what_is_missing(tmp_path: Path) -> None:
    path = write_manifest_file(tmp_path, manifest_dict(name="empty"))
    built = build_report(path)
    assert built.index == (tmp_path / "run" / "report" / "index.html").resolve()
    html = built.index.read_text()
    for stage in STAGE_ORDER:
        assert f"stage {stage}: no result yet" in html
    assert "no demonstrations: the record stage has no result" in html
    assert "the train stage has no result" in html
    assert len(built.missing) == len(STAGE_ORDER)


def test_a_finished_run_renders_its_tree_tables_and_own_figures(tmp_path: Path) -> None:
    path = finished_test_run(tmp_path)
    built = build_report(path, tmp_path / "out")
    html = built.index.read_text()
    manifest = load_manifest(path).manifest
    tree = manifest.results.segment.data.demos["demo_000"].tree
    assert [n.id for n in tree.walk()] == ["0", "1", "2"]
    for node in tree.walk():
        assert f'data-node="{node.id}"' in html
    assert html.count('class="node"') == 3
    assert "<dd>moves part 1" in html and "<dd>moves whole" in html  # the annotations
    assert "Reward validation" in html and "2/2 leaves passed" in html
    # the segment test backend draws nothing: the report draws the comparison itself
    figure = tmp_path / "out" / "figures" / "segmentation_demo_000.png"
    assert figure.stat().st_size > 5_000
    assert 'src="figures/segmentation_demo_000.png"' in html
    assert any("drawn by the report from the trees" in line for line in built.missing)
    # self-contained: no network, no absolute link, nothing outside the page but run files
    assert "http://" not in html and "https://" not in html and "//" not in "".join(links(html))
    assert all(not link.startswith("/") for link in links(html))
    # the stage table: every stage up to date, with its backend
    assert html.count("up to date") == len(STAGE_ORDER)
    assert "test_segment" in html


def test_missing_files_are_noted_in_the_page_not_linked(tmp_path: Path) -> None:
    path = finished_test_run(tmp_path)
    raw = json.loads(path.read_text())
    demo = raw["results"]["record"]["data"]["demos"][0]
    demo["video"] = "run/record/gone.mp4"
    demo["sheet"] = "run/record/gone.png"
    path.write_text(json.dumps(raw))
    built = build_report(path)
    html = built.index.read_text()
    assert "demo_000 video: run/record/gone.mp4 is not on disk" in built.missing
    assert "<video" not in html and "gone.png" not in links(html)
    assert "<code>run/record/gone.mp4</code> is missing" in html


def test_comparison_rows_render_in_their_section(tmp_path: Path) -> None:
    from pipeline.compare import Row

    path = write_manifest_file(tmp_path, manifest_dict(name="swept"))
    rows = [
        ComparisonRow("base", "task_success.chain", 5, 0.42, 0.2, 0.61, 0.4, 0.1, 0.8),
        # arter compare's own rows go in as they are
        Row(configuration="chain.rounds=3", metric="task_success.chain", n=1, mean=0.6,
            ci_low=None, ci_high=None, iqm=0.6, min=0.6, max=0.6, values={"seed 0": 0.6}),
    ]  # fmt: skip
    comparison = Comparison(rows, note="protocol default")
    html = build_report(path, comparison=comparison).index.read_text()
    section = html[html.index('id="comparison"') :]
    assert "task_success.chain" in section and "chain.rounds=3" in section
    assert "[0.2, 0.61]" in section and "protocol default" in section
    assert "no sweep given" not in section
    plain = build_report(path).index.read_text()
    assert "no sweep given" in plain[plain.index('id="comparison"') :]


def _seed_runs(folder: Path, rates: list[float], protocol: str | None = None) -> list[Path]:
    """Finished manifests of one configuration, one train rate per seed."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for seed, rate in enumerate(rates):
        done = {"status": "ok", "metrics": {"rate": rate}}
        extra = {"protocol": protocol} if protocol else {}
        data = manifest_dict(name=f"swept-seed{seed}", seed=seed, results={"train": done}, **extra)
        paths.append(write_manifest_file(folder, data, f"swept-seed{seed}.json"))
    return paths


def test_a_sweep_given_to_the_report_fills_its_comparison_with_a_plot(tmp_path: Path) -> None:
    runs = _seed_runs(tmp_path / "sweep", [0.2, 0.4, 0.6])
    report = build_report(runs[0], tmp_path / "page", sweeps=runs, metrics=["train:rate"])
    html = report.index.read_text()
    section = html[html.index('id="comparison"') :]
    assert "train:rate" in section and "no sweep given" not in section
    assert "3 source(s)" in section and "stepping-v1" in section
    assert 'src="figures/comparison.png"' in section
    assert (tmp_path / "page" / "figures" / "comparison.png").stat().st_size > 1000


def _arter(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "pipeline", *args],
        cwd=REPO,
        env=subprocess_env(),
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def test_cli_writes_the_report_and_a_missing_manifest_is_one_line(tmp_path: Path) -> None:
    path = write_manifest_file(tmp_path, manifest_dict(name="cli-report"))
    out = _arter("report", str(path), "-o", str(tmp_path / "page"))
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "page" / "index.html").is_file()
    assert "index.html (0." in out.stdout and "5 things missing" in out.stdout
    gone = _arter("report", str(tmp_path / "nope.json"))
    assert gone.returncode == 2 and gone.stdout == ""
    assert gone.stderr.strip().splitlines() == [f"{tmp_path / 'nope.json'}: $: file not found"]


@pytest.mark.slow
def test_the_report_of_a_real_run_links_its_files_and_stays_small(finished_run: Path) -> None:
    built = build_report(finished_run)
    manifest = load_manifest(finished_run).manifest
    html = built.index.read_text()
    tree = manifest.results.segment.data.demos["demo_000"].tree
    # a phase kept whole at its layer and its child are one entry, with one clip
    entries = sum(not n.kept_whole for n in tree.walk())
    assert entries < len(list(tree.walk()))  # the default trees have such phases
    # a video, a sheet and the segment stage's figure per demo, a keyframe and a clip per
    # entry, the curves, a best episode per controller: all the run's own files, linked
    curves = sum(p.endswith(".png") for p in manifest.results.train.artifacts.values())
    assert built.linked == 3 + 2 * entries + curves + 3
    assert built.folder_bytes < 1_000_000 and not (built.index.parent / "figures").exists()
    report_dir = built.index.parent
    for link in links(html):
        if link.startswith("#"):
            continue
        assert (report_dir / link).resolve().is_file(), link
    assert 'src="../record/demo_000.mp4"' in html
    assert "tensorboard --logdir run/train" in html
    assert built.missing == []
    # the tables are the metrics the stages stored
    from pipeline.report import tables

    layers = tables.segment_layers(manifest)
    stored = manifest.results.segment.metrics["layers"]
    assert layers is not None
    assert [row[4] for row in layers.rows[: len(stored)]] == [layer["f1"] for layer in stored]
    task = tables.task_success(manifest)
    success = manifest.results.train.metrics["task_success"]
    assert task is not None and {row[0]: row[1] for row in task.rows} == success


def test_task_success_reads_per_controller_dicts_and_single_numbers(tmp_path: Path) -> None:
    from pipeline.report import tables

    path = finished_test_run(tmp_path)
    raw = json.loads(path.read_text())
    metrics = raw["results"]["train"]["metrics"]
    metrics.update(task_success=0.25, crossed_obstacle=0.5, progress=0.6, falls=0.1)
    path.write_text(json.dumps(raw))
    single = tables.task_success(load_manifest(path).manifest)
    assert single is not None and single.rows == [["test_train", 0.25, 0.5, 0.6, 0.1, None]]
    metrics.update(
        task_success={"chain": 0.5, "ppo": 0.0},
        crossed_obstacle={"chain": 1.0, "ppo": 0.0},
        progress={"chain": 0.9, "ppo": 0.1},
        falls={"chain": 0.0},
        goal_after_miss={"chain": 0.4, "ppo": None},
        chain_links={
            "1": {"started": 4, "reached": 0.75},
            "2": {
                "started": 4,
                "reached": 0.5,
                "missed_gates": {"q_boom > 0.4": {"runs": 2, "shortfall_median": 0.03}},
            },
        },
        chain_failures={"2": {"fell": 1, "collision": 1}},
    )
    path.write_text(json.dumps(raw))
    manifest = load_manifest(path).manifest
    both = tables.task_success(manifest)
    assert both is not None
    assert both.rows == [["chain", 0.5, 1.0, 0.9, 0.0, 0.4], ["ppo", 0.0, 0.0, 0.1, None, None]]
    links = tables.chain_links(manifest)
    assert links is not None
    assert links.rows == [
        ["1", 4, 0.75, "", ""],
        ["2", 4, 0.5, "q_boom > 0.4 (2x, 0.03 short)", "collision 1, fell 1"],
    ]
    metrics["chain_links"] = "not a table"
    path.write_text(json.dumps(raw))
    assert tables.chain_links(load_manifest(path).manifest) is None  # another shape: no table


def test_cli_compares_a_sweep_in_the_report_and_refuses_a_metric_without_one(
    tmp_path: Path,
) -> None:
    runs = _seed_runs(tmp_path / "sweep", [0.5, 1.0])
    page = tmp_path / "page"
    out = _arter("report", str(runs[0]), "-o", str(page), "--sweep", str(runs[0]),
                 "--sweep", str(runs[1]), "--metric", "train:rate")  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "train:rate" in (page / "index.html").read_text()
    alone = _arter("report", str(runs[0]), "-o", str(page), "--metric", "train:rate")
    assert alone.returncode == 2 and len(alone.stderr.strip().splitlines()) == 1
    assert "--sweep" in alone.stderr
