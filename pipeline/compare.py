"""``arter compare``: results over seeds, per configuration, with 95 % intervals.

Owns: reading finished manifests (a sweep folder's children, or manifests named one by one;
a child that cannot be read is reported and the others compared), grouping them into
configurations (a sweep child's settings; for loose manifests their config without seeds
and names), one value per manifest per metric (by default from its latest re-evaluation,
``results.train.evaluations``; ``stage:path`` reads a stage's own metrics), and per
configuration the number of seeds, the mean with a 95 % percentile bootstrap interval
(``scipy.stats.bootstrap``, fixed random state: the same folder gives the same table), the
interquartile mean, min and max, and the per-seed values. Results measured under different
evaluation protocols are refused, never mixed; a metric a manifest lacks is listed as
missing there, never counted as zero. A configuration is its settings, not its code: when
its seeds ran different code in some stage (``results.<stage>.inputs.code``: one sweep's
seeds 0-2 before a change, another's 3-4 after it), the table says which seeds ran which
version, so that a reader can tell a refactor's merge from a mixed experiment.
"""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from pipeline.store import LoadedManifest, load_manifest
from pipeline.sweep import load_spec
from stages.base import StageError
from stages.evaluations import latest_evaluation

BOOTSTRAP_RESAMPLES = 10_000
CONFIDENCE = 0.95


class Source(BaseModel):
    """One manifest to compare, and the configuration it belongs to."""

    model_config = ConfigDict(arbitrary_types_allowed=True)

    name: str
    configuration: str
    seed: int | None = None
    loaded: Any = None  # LoadedManifest
    origin: str = ""  # the path named on the command line it came from


class Row(BaseModel):
    """One configuration's values of one metric."""

    configuration: str
    metric: str
    n: int = Field(description="Seeds with a value.")
    mean: float | None
    ci_low: float | None = Field(description="95 % percentile bootstrap interval of the mean.")
    ci_high: float | None
    iqm: float | None = Field(description="Interquartile mean (25 % trimmed).")
    min: float | None
    max: float | None
    values: dict[str, float] = Field(description="Per seed (or manifest): its value.")
    missing: list[str] = Field(default_factory=list, description="Manifests without it.")


class Problem(BaseModel):
    source: str
    reason: str


class CodeVersions(BaseModel):
    """One stage of one configuration whose seeds ran more than one version of its code."""

    configuration: str
    stage: str
    versions: dict[str, list[str]] = Field(
        description="Code hash (first 10 characters) -> the seeds (or manifests) that ran it."
    )


class ComparisonTable(BaseModel):
    metrics: list[str]
    protocol: str | None
    rows: list[Row]
    problems: list[Problem] = Field(default_factory=list)
    code: list[CodeVersions] = Field(
        default_factory=list, description="Configurations whose seeds ran different code."
    )


def _config_label(loaded: LoadedManifest) -> str:
    """A loose manifest's configuration: its config without seeds, names and folders."""
    config = {
        k: json.loads(json.dumps(v))
        for k, v in loaded.raw.items()
        if k not in ("results", "history")
    }
    for key in ("seed", "name", "run_dir", "shared_dirs", "$schema"):
        config.pop(key, None)
    for stage in (config.get("stages") or {}).values():
        if isinstance(stage, dict):
            stage.pop("seed", None)
    digest = hashlib.sha256(json.dumps(config, sort_keys=True).encode()).hexdigest()[:8]
    name = re.sub(r"-seed\d+$", "", loaded.manifest.name)
    return f"{name} [{digest}]"


def collect_sources(paths: list[Path]) -> tuple[list[Source], list[Problem]]:
    sources, problems = [], []
    for path in paths:
        spec = load_spec(path) if path.is_dir() else None
        if path.is_dir() and spec is None:
            problems.append(Problem(source=str(path), reason="a folder without sweep.json"))
            continue
        entries = (
            [(path / c.manifest, c.name, c.configuration, c.seed) for c in spec.children]
            if spec is not None
            else [(path, path.stem, None, None)]
        )
        for manifest, name, configuration, seed in entries:
            try:
                loaded = load_manifest(manifest)
            except StageError as exc:
                problems.append(Problem(source=name, reason=str(exc).splitlines()[0]))
                continue
            label = configuration if configuration is not None else _config_label(loaded)
            sources.append(
                Source(name=name, configuration=label, seed=seed, loaded=loaded, origin=str(path))
            )
    return _told_apart(sources), problems


def _told_apart(sources: list[Source]) -> list[Source]:
    """Sources whose configuration label comes from more than one sweep folder (every
    sweep's unchanged arm is ``base``) and whose configs differ get the folder's name
    before it, so that two sweeps of different manifests are two rows. Folders holding the
    same configuration (one sweep's seeds 0-2, another's 3-4) stay one row."""
    by_label: dict[str, list[Source]] = {}
    for source in sources:
        by_label.setdefault(source.configuration, []).append(source)
    origins = [Path(p) for p in dict.fromkeys(s.origin for s in sources)]
    names = [o.name for o in origins]
    prefix = {str(o): o.name if names.count(o.name) == 1 else str(o) for o in origins}
    differing = {
        label
        for label, members in by_label.items()
        if len({m.origin for m in members}) > 1
        and len({_config_label(m.loaded) for m in members}) > 1
    }
    return [
        s.model_copy(update={"configuration": f"{prefix[s.origin]}: {s.configuration}"})
        if s.configuration in differing
        else s
        for s in sources
    ]


def _lookup(value: Any, path: str) -> Any:
    for part in path.split("."):
        if isinstance(value, dict) and part in value:
            value = value[part]
        elif isinstance(value, list) and part.isdigit() and int(part) < len(value):
            value = value[int(part)]
        else:
            return None
    return value


def metric_value(
    loaded: LoadedManifest,
    metric: str,
    obstacle_height: float | None = None,
    seed_offset: int | None = None,
) -> tuple[float | None, str | None]:
    """The manifest's value of ``metric``, and the protocol digest it was measured under.

    Without a ``stage:`` prefix the value comes from the latest re-evaluation at
    ``obstacle_height`` (default: the manifest's own box), and with ``seed_offset`` the
    latest of those whose episode seeds started there.
    """
    stage, sep, path = metric.partition(":")
    if not sep:  # the latest re-evaluation of the trained agents
        train = loaded.manifest.results.train
        box = (
            obstacle_height if obstacle_height is not None else loaded.manifest.env.obstacle.height
        )
        evaluation = latest_evaluation(train.evaluations if train else [], box, seed_offset)
        if evaluation is None:
            return None, None
        value = _lookup(evaluation.as_metrics(), metric)
        digest = f"{evaluation.protocol}@{evaluation.protocol_digest}"
    else:
        result = loaded.manifest.results.get(stage)
        value = None if result is None else _lookup(result.metrics, path)
        digest = f"{loaded.manifest.protocol} (stage metrics)"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None, digest
    return float(value), digest


def statistics(values: list[float]) -> dict[str, float | None]:
    """Mean, 95 % bootstrap interval of the mean, IQM, min, max (None without values)."""
    from scipy import stats

    if not values:
        return dict.fromkeys(("mean", "ci_low", "ci_high", "iqm", "min", "max"))
    data = np.asarray(values, dtype=float)
    low = high = None
    if len(data) > 1 and np.ptp(data) > 0:
        interval = stats.bootstrap(
            (data,),
            np.mean,
            confidence_level=CONFIDENCE,
            n_resamples=BOOTSTRAP_RESAMPLES,
            method="percentile",
            random_state=np.random.default_rng(0),
        ).confidence_interval
        low, high = float(interval.low), float(interval.high)
    elif len(data) > 1:  # all seeds agree: the interval is the value
        low = high = float(data[0])
    return {
        "mean": float(data.mean()),
        "ci_low": low,
        "ci_high": high,
        "iqm": float(stats.trim_mean(data, 0.25)),
        "min": float(data.min()),
        "max": float(data.max()),
    }


def _protocol_name(label: str) -> str:
    """``stepping-v1`` of ``stepping-v1@<digest>`` or ``stepping-v1 (stage metrics)``."""
    return label.split("@")[0].split(" (")[0]


def _refuse_mixed_protocols(protocols: dict[str, set[str]]) -> None:
    """One protocol per metric over the sources, and one protocol name over the metrics (a
    stage's own metrics and a re-evaluation of the same run sit in one table; results of
    different protocols never do)."""
    mixed = [labels for labels in protocols.values() if len(labels) > 1]
    names = {_protocol_name(label) for labels in protocols.values() for label in labels}
    if mixed or len(names) > 1:
        shown = mixed[0] if mixed else set().union(*protocols.values())
        raise StageError(
            "compare: these results were measured under different evaluation protocols ("
            + ", ".join(sorted(shown))
            + "); compare results of one protocol"
        )


def _source_key(source: Source) -> str:
    return str(source.seed) if source.seed is not None else source.name


def _by_configuration(sources: list[Source]) -> dict[str, list[Source]]:
    groups: dict[str, list[Source]] = {}
    for source in sources:
        groups.setdefault(source.configuration, []).append(source)
    return groups


def code_versions(sources: list[Source]) -> list[CodeVersions]:
    """Per configuration and stage, the code versions its seeds ran, where there are several
    (a result recorded before code was fingerprinted counts as the version "unknown")."""
    from stages import STAGE_ORDER

    found = []
    for configuration, members in _by_configuration(sources).items():
        for stage in STAGE_ORDER:
            versions: dict[str, list[str]] = {}
            for source in members:
                result = source.loaded.manifest.results.get(stage)
                if result is None:
                    continue
                code = str(result.inputs.get("code") or "unknown")[:10]
                versions.setdefault(code, []).append(_source_key(source))
            if len(versions) > 1:
                found.append(
                    CodeVersions(configuration=configuration, stage=stage, versions=versions)
                )
    return found


def compare_sources(
    paths: list[Path],
    metrics: list[str],
    obstacle_height: float | None = None,
    seed_offset: int | None = None,
) -> ComparisonTable:
    sources, problems = collect_sources(paths)
    if not sources:
        raise StageError(
            "compare: no manifest could be read"
            + "".join(f"; {p.source}: {p.reason}" for p in problems[:3])
        )
    rows: list[Row] = []
    protocols: dict[str, set[str]] = {}  # metric -> the protocols its values were measured under
    for metric in metrics:
        for configuration, members in _by_configuration(sources).items():
            values: dict[str, float] = {}
            missing = []
            for source in members:
                value, protocol = metric_value(source.loaded, metric, obstacle_height, seed_offset)
                if value is None:
                    missing.append(source.name)
                    continue
                if protocol is not None:
                    protocols.setdefault(metric, set()).add(protocol)
                key = _source_key(source)
                if key in values:  # the same seed of one configuration twice: not a new seed
                    reason = f"seed {key} of {configuration} is counted from another folder"
                    if Problem(source=source.name, reason=reason) not in problems:
                        problems.append(Problem(source=source.name, reason=reason))
                    continue
                values[key] = value
            rows.append(
                Row(
                    configuration=configuration,
                    metric=metric,
                    n=len(values),
                    values=values,
                    missing=missing,
                    **statistics(list(values.values())),
                )
            )
    _refuse_mixed_protocols(protocols)
    labels = sorted(set().union(*protocols.values())) if protocols else []
    protocol = "; ".join(labels) if labels else None
    return ComparisonTable(
        metrics=metrics,
        protocol=protocol,
        rows=rows,
        problems=problems,
        code=code_versions(sources),
    )


def _number(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


def format_table(table: ComparisonTable) -> list[str]:
    lines = [f"protocol: {table.protocol or 'none'}"]
    header = ("configuration", "metric", "n", "mean", "95% CI", "IQM", "min", "max")
    body = []
    for row in table.rows:
        interval = "-" if row.ci_low is None else f"[{_number(row.ci_low)}, {_number(row.ci_high)}]"
        body.append(
            (row.configuration, row.metric, str(row.n), _number(row.mean), interval,
             _number(row.iqm), _number(row.min), _number(row.max))
        )  # fmt: skip
    widths = [max(len(r[i]) for r in [header, *body]) for i in range(len(header))]
    for cells in [header, *body]:
        lines.append("  ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True)))
    for row in table.rows:
        values = ", ".join(f"{k}: {v:.3f}" for k, v in row.values.items())
        lines.append(f"{row.configuration} / {row.metric}: {values or 'no values'}")
        if row.missing:
            lines.append(f"  missing in: {', '.join(row.missing)}")
    # one line per configuration and split of its seeds, naming the stages split that way
    splits: dict[tuple[str, tuple[tuple[str, ...], ...]], list[str]] = {}
    for mixed in table.code:
        split = tuple(sorted(tuple(keys) for keys in mixed.versions.values()))
        splits.setdefault((mixed.configuration, split), []).append(mixed.stage)
    for (configuration, split), stages in splits.items():
        groups = " | ".join(", ".join(keys) for keys in split)
        lines.append(
            f"code: {configuration}: seeds {groups} ran different code in {', '.join(stages)} "
            "(results.<stage>.inputs.code)"
        )
    for problem in table.problems:
        lines.append(f"not compared: {problem.source}: {problem.reason}")
    return lines


#: Panels per row of the comparison plot: more metrics wrap onto further rows.
PLOT_COLUMNS = 3


def plot_comparison(table: ComparisonTable, path: Path) -> Path:
    """One panel per metric (at most PLOT_COLUMNS a row, configurations named once per row):
    each configuration's mean with its interval, and its seeds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    metrics = table.metrics
    labels = list(dict.fromkeys(r.configuration for r in table.rows))
    columns = min(PLOT_COLUMNS, len(metrics))
    lines = -(-len(metrics) // columns)
    figure, axes = plt.subplots(
        lines,
        columns,
        figsize=(1.5 + 4 * columns, lines * (1.0 + 0.45 * len(labels))),
        squeeze=False,
        sharey=True,
    )
    for index, axis in enumerate(axes.flat):
        if index >= len(metrics):
            axis.set_visible(False)
            continue
        metric = metrics[index]
        for row in (r for r in table.rows if r.metric == metric):
            y = labels.index(row.configuration)
            axis.scatter(list(row.values.values()), [y] * row.n, color="0.6", s=14, zorder=2)
            if row.mean is not None:
                low = row.mean - (row.ci_low if row.ci_low is not None else row.mean)
                high = (row.ci_high if row.ci_high is not None else row.mean) - row.mean
                axis.errorbar(row.mean, y, xerr=[[low], [high]], fmt="o", color="C0", capsize=4)
        axis.set_yticks(range(len(labels)), labels)
        axis.set_ylim(-0.6, len(labels) - 0.4)
        axis.set_title(metric, fontsize=9)
        axis.grid(axis="x", alpha=0.3)
    figure.suptitle(f"mean and 95 % bootstrap interval over seeds ({table.protocol or '-'})")
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path
