"""The report's sweep section: ``arter compare``'s table over sweep folders, with its plot.

``arter report MANIFEST --sweep DIR`` puts the comparison of one or more sweep folders (or
finished manifests) beside the run it reports: the same rows ``arter compare`` prints (one
per configuration and metric, with the 95 % bootstrap interval over seeds), its plot drawn
into the report's own ``figures/`` folder, and a note naming the evaluation protocol and the
children that could not be compared.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from pipeline.compare import ComparisonTable, compare_sources, plot_comparison
from pipeline.report.media import MediaResolver
from pipeline.report.view import Comparison

#: What a sweep section compares when no metric is named (``arter compare``'s default).
DEFAULT_METRICS = ("task_success.chain",)


def _note(table: ComparisonTable, sources: Sequence[Path]) -> str:
    parts = [f"{len(sources)} source(s); protocol {table.protocol or 'none recorded'}"]
    parts += [f"not compared: {p.source} ({p.reason})" for p in table.problems]
    missing = sorted({name for row in table.rows for name in row.missing})
    if missing:
        parts.append("without the metric: " + ", ".join(missing))
    return "; ".join(parts)


def sweep_comparison(
    sources: Sequence[Path],
    out_dir: Path,
    metrics: Sequence[str] = DEFAULT_METRICS,
    obstacle_height: float | None = None,
) -> Comparison:
    """The comparison of ``sources`` for the report written to ``out_dir``; refused (a
    StageError) where ``arter compare`` refuses, for example across protocols."""
    table = compare_sources(list(sources), list(metrics), obstacle_height)
    plot = plot_comparison(table, out_dir / "figures" / "comparison.png")
    resolver = MediaResolver(manifest_dir=out_dir, out_dir=out_dir)
    media = resolver.own(plot, "image", "comparison-plot", "sweep comparison")
    return Comparison(rows=table.rows, plot=media, note=_note(table, sources))
