"""The experiment commands of the ``arter`` CLI: ``sweep`` and ``compare``.

Registered on the main app by :func:`register` (pipeline/cli.py). Bad input (an unknown
``--set`` key, a value of the wrong type, a malformed seed list) stops before anything runs
with one line and exit 2, like every other command.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Annotated

import typer

from stages.base import StageError


def sweep(
    base: Annotated[Path, typer.Argument(help="The base manifest.")],
    seeds: Annotated[str, typer.Option("--seeds", help="Seeds: 0-4, or 0,3,7.")] = "0",
    seed_stage: Annotated[
        str,
        typer.Option(
            "--seed-stage",
            help="Whose seed they are: a stage (its own seed; the stages before it are shared "
            "by all children) or 'manifest' (every stage reruns per seed).",
        ),
    ] = "train",
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set",
            metavar="KEY=V1,V2",
            help="A setting to vary, as a dotted key of the manifest (repeatable): every "
            "combination of values becomes children, one per seed.",
        ),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Sweep folder (default: <run folder>-sweep beside it)."),
    ] = None,
    dry_run: Annotated[
        bool, typer.Option("--dry-run", help="Write the folder and list the children; run nothing.")
    ] = False,
    evaluate: Annotated[
        int | None,
        typer.Option(
            "--evaluate", min=1, metavar="N", help="Re-evaluate each finished child on N episodes."
        ),
    ] = None,
    seed_offset: Annotated[
        int, typer.Option("--seed-offset", min=0, help="...with episode seeds from K.")
    ] = 1_000_000,
    heights: Annotated[
        str | None,
        typer.Option(
            "--evaluate-heights",
            metavar="H1,H2",
            help="...also at these box heights (m), besides the manifest's own.",
        ),
    ] = None,
) -> None:
    """Run one base manifest over seeds and settings; shared upstream stages run once."""
    from pipeline.store import load_manifest
    from pipeline.sweep import EvaluationRequest, parse_seeds, parse_set, plan_sweep
    from pipeline.sweep_run import run_pinned, write_sweep

    sets = [parse_set(text) for text in set_ or []]
    if out is None:
        loaded = load_manifest(base)
        out = loaded.run_dir.parent / f"{loaded.run_dir.name}-sweep"
    request = None
    if evaluate is not None:
        try:
            extra = [float(h) for h in heights.split(",")] if heights else []
        except ValueError:
            raise StageError(
                f"--evaluate-heights {heights!r}: heights in m, like 0.7,0.9"
            ) from None
        request = EvaluationRequest(
            episodes=evaluate, seed_offset=seed_offset, obstacle_heights=[None, *extra]
        )
    elif heights:
        raise StageError("--evaluate-heights goes with --evaluate N")
    plan = plan_sweep(base, out, parse_seeds(seeds), seed_stage, sets, request)
    spec = write_sweep(out, plan)
    typer.echo(f"sweep {out}: {len(spec.children)} children, {len(spec.groups)} shared groups")
    for group, stages in spec.groups.items():
        members = sum(c.shared == group for c in spec.children)
        typer.echo(f"  shared {group}: {', '.join(stages)} for {members} children")
    for child in spec.children:
        typer.echo(f"  {child.name}: {out / child.manifest}")
    if dry_run:
        return
    code = run_pinned(out, ["sweep-run", str(out)])
    if code:
        raise typer.Exit(code)


def sweep_run(out: Annotated[Path, typer.Argument(help="A sweep folder.")]) -> None:
    """Run a sweep folder's flows (what `arter sweep` starts from the sweep's copy of the code)."""
    from pipeline.server import LocalPrefectServer
    from pipeline.sweep import load_spec
    from pipeline.sweep_run import PINNED_ENV, summary_lines

    spec = load_spec(out)
    if spec is None:
        raise StageError(f"{out} is not a sweep folder (no sweep.json): run `arter sweep` first")
    if not os.environ.get(PINNED_ENV):
        typer.echo(f"note: running the current code, not {out}/tree (use `arter sweep`)")

    def import_flows() -> None:  # done while the server starts
        import pipeline.sweep_flow  # noqa: F401

    with LocalPrefectServer(home=out / ".prefect", while_starting=import_flows):
        from pipeline.flows import drain_to_api
        from pipeline.sweep_flow import sweep_flow

        try:
            state = sweep_flow(str(out), return_state=True)
        finally:
            drain_to_api()
    for line in summary_lines(out, spec):
        typer.echo(line)
    if not state.is_completed():
        raise StageError(" ".join(str(state.result(raise_on_failure=False)).split()))
    if any(v != "ok" for v in state.result().values()):
        raise typer.Exit(1)


def compare(
    sources: Annotated[list[Path], typer.Argument(help="Sweep folders and/or finished manifests.")],
    metric: Annotated[
        list[str] | None,
        typer.Option(
            "--metric",
            help="What to compare (repeatable), e.g. task_success.chain (from the latest "
            "re-evaluation), segment:layers.2.f1 (a stage's metrics).",
        ),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="One JSON object.")] = False,
    plot: Annotated[
        Path | None, typer.Option("--plot", metavar="FILE.png", help="Draw the intervals.")
    ] = None,
    obstacle_height: Annotated[
        float | None,
        typer.Option("--obstacle-height", help="Use the re-evaluations at this box height (m)."),
    ] = None,
    seed_offset: Annotated[
        int | None,
        typer.Option(
            "--seed-offset",
            min=0,
            help="Use the re-evaluations whose episode seeds started at K (a run evaluated on "
            "two seed sets, e.g. the selection seeds and fresh ones).",
        ),
    ] = None,
) -> None:
    """One row per configuration over its seeds: n, mean and 95 % interval, IQM, min, max."""
    from pipeline.compare import compare_sources, format_table, plot_comparison

    table = compare_sources(sources, metric or ["task_success.chain"], obstacle_height, seed_offset)
    if as_json:
        sys.stdout.write(json.dumps(table.model_dump(mode="json")) + "\n")
    else:
        for line in format_table(table):
            typer.echo(line)
    if plot is not None:
        plot_comparison(table, plot)
        if not as_json:
            typer.echo(f"plot: {plot}")


def register(app: typer.Typer) -> None:
    app.command()(sweep)
    app.command("sweep-run", hidden=True)(sweep_run)
    app.command()(compare)
