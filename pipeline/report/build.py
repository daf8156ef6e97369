"""Writing the report: the view rendered through the Jinja2 templates into ``index.html``.

The templates (``pipeline/report/templates``, package data) inline their style sheet and
script, so the page needs nothing but the run's own files, which it links by relative
path. The report folder holds ``index.html`` and the figures the report draws itself
(``figures/``); its size is reported separately from the run files it links.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline.report.comparison import DEFAULT_METRICS, sweep_comparison
from pipeline.report.view import Comparison, ReportView, report_view
from pipeline.store import load_manifest, write_atomic

#: Where ``arter report`` writes by default, inside the run folder.
DEFAULT_FOLDER = "report"


@dataclass
class ReportFiles:
    """What :func:`build_report` wrote."""

    index: Path
    folder_bytes: int  # index.html and the report's own figures
    linked: int  # run files the page links
    linked_bytes: int
    missing: list[str]


def cell(value: Any) -> str:
    """A table cell: floats to 4 significant digits (whole ones as integers), flags as ✓/✗,
    None as a dash."""
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "✓" if value else "✗"
    if isinstance(value, float):
        if not math.isfinite(value) or value == int(value):
            return f"{value:.0f}" if math.isfinite(value) else str(value)
        return f"{value:.4g}" if abs(value) < 1000 else f"{value:.0f}"
    return str(value)


def seconds(value: float | None) -> str:
    if value is None:
        return "–"
    minutes, rest = divmod(value, 60)
    return f"{int(minutes)} min {rest:.0f} s" if minutes else f"{rest:.1f} s"


def template_environment() -> Any:
    """The Jinja2 environment of the report's templates, with their filters."""
    from jinja2 import Environment, PackageLoader, StrictUndefined, select_autoescape

    environment = Environment(
        loader=PackageLoader("pipeline.report", "templates"),
        autoescape=select_autoescape(["html", "j2"], default_for_string=True),
        undefined=StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
    )
    environment.filters["cell"] = cell
    environment.filters["seconds"] = seconds
    return environment


def render(view: ReportView) -> str:
    """The page's HTML."""
    return str(template_environment().get_template("report.html.j2").render(v=view))


def _linked(view: ReportView) -> list[Path]:
    """Every run file the page links (existing ones), to size what the report shows."""
    from pipeline.report.media import Media
    from pipeline.report.tree import NodeView

    found: list[Media] = []
    for demo in view.demos:
        found += [m for m in (demo.video, demo.sheet, demo.segmentation) if m is not None]
        todo: list[NodeView] = [demo.tree] if demo.tree else []
        while todo:
            node = todo.pop()
            found += [m for m in (node.keyframe, node.clip) if m is not None]
            todo += node.children
    found += view.train.curves + view.train.videos
    return [Path(view.manifest_dir) / m.stored for m in found if not m.missing]


def build_report(
    manifest_path: str | Path,
    out_dir: str | Path | None = None,
    comparison: Comparison | None = None,
    sweeps: Sequence[Path] = (),
    metrics: Sequence[str] = DEFAULT_METRICS,
) -> ReportFiles:
    """Write the report of the run in ``manifest_path`` to ``out_dir`` (default: the run
    folder's ``report/``); a missing manifest is a ManifestError, missing results are notes.
    ``sweeps`` (sweep folders or manifests) become the comparison section, over ``metrics``."""
    loaded = load_manifest(manifest_path)
    folder = Path(out_dir) if out_dir is not None else loaded.run_dir / DEFAULT_FOLDER
    folder.mkdir(parents=True, exist_ok=True)
    folder = folder.resolve()
    if sweeps:
        comparison = sweep_comparison(sweeps, folder, metrics)
    view = report_view(loaded, folder, comparison)
    index = folder / "index.html"
    write_atomic(index, render(view))
    index.chmod(0o644)  # a page to serve: readable by all, as the figures beside it
    own = [p for p in folder.rglob("*") if p.is_file()]
    linked = [p for p in dict.fromkeys(_linked(view)) if p.is_file() and folder not in p.parents]
    return ReportFiles(
        index=index,
        folder_bytes=sum(p.stat().st_size for p in own),
        linked=len(linked),
        linked_bytes=sum(p.stat().st_size for p in linked),
        missing=view.missing,
    )
