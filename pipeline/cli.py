"""The ``arter`` command line (also ``python -m pipeline``).

Every error reaches the user as one line on stderr and a non-zero exit: 2 for bad input
(an invalid manifest, a missing upstream result, a bad expression), 1 for a stage that ran
and failed. ``ARTER_DEBUG=1`` shows tracebacks instead. ``validate``, ``schema``,
``status`` and ``show`` never import Prefect, torch or MuJoCo, so they answer at once;
only ``run`` imports the flows.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from pipeline.errors import ManifestError
from stages.base import StageError

EXIT_FAILED = 1
EXIT_BAD_INPUT = 2

ManifestArg = Annotated[Path, typer.Argument(help="Manifest file.")]

app = typer.Typer(
    name="arter",
    help="Subtask discovery and option training for ARTER stepping: run and inspect manifests.",
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)


class Failed(Exception):
    """A stage ran and failed (exit 1), as opposed to bad input (exit 2)."""


def _echo_err(line: str) -> None:
    typer.echo(line, err=True)


@app.command()
def validate(
    manifests: Annotated[list[Path], typer.Argument(help="Manifest files to check.")],
) -> None:
    """Check manifests: exit 0 when all are valid, else 2 with `FILE: json.path: message` lines."""
    from pipeline.store import load_manifest

    bad = False
    for path in manifests:
        try:
            load_manifest(path)
        except ManifestError as exc:
            bad = True
            for line in exc.lines():
                _echo_err(line)
        else:
            typer.echo(f"{path}: ok")
    if bad:
        raise typer.Exit(EXIT_BAD_INPUT)


@app.command()
def schema(
    output: Annotated[Path | None, typer.Option("--output", "-o", help="Write here.")] = None,
) -> None:
    """Print the manifest's JSON Schema (manifests/schema.json is this output)."""
    from pipeline.manifest import json_schema

    text = json.dumps(json_schema(), indent=2) + "\n"
    if output is None:
        sys.stdout.write(text)
    else:
        from pipeline.store import write_atomic

        write_atomic(output, text)


@app.command()
def status(
    manifest: ManifestArg,
    as_json: Annotated[bool, typer.Option("--json", help="One JSON object on stdout.")] = False,
) -> None:
    """Per stage: not configured, missing, up to date, stale (why), failed (error), running."""
    from pipeline.fingerprint import stage_states
    from pipeline.store import load_manifest

    loaded = load_manifest(manifest)
    states = stage_states(loaded.manifest, loaded.manifest_dir)
    if as_json:
        payload = {"manifest": str(manifest), "stages": {s.stage: s.as_dict() for s in states}}
        sys.stdout.write(json.dumps(payload) + "\n")
        return
    from rich.console import Console
    from rich.table import Table

    colours = {
        "up to date": "green",
        "stale": "yellow",
        "failed": "red",
        "missing": "cyan",
        "running": "magenta",
        "not configured": "dim",
    }
    table = Table(title=f"{manifest} ({loaded.manifest.name})")
    for column in ("stage", "backend", "state", "why / error", "finished"):
        table.add_column(column)
    for s in states:
        colour = colours.get(s.state, "")
        table.add_row(
            s.stage,
            s.backend or "-",
            f"[{colour}]{s.state}[/{colour}]",
            "; ".join(s.reasons) or "-",
            (s.finished or "-")[:19],
        )
    Console().print(table)


@app.command()
def show(manifest: ManifestArg) -> None:
    """The manifest as a tree: config summary, stage states and the segment trees."""
    from rich.console import Console

    from pipeline.show import manifest_tree
    from pipeline.store import load_manifest

    Console().print(manifest_tree(load_manifest(manifest)))


@app.command()
def evaluate(
    manifest: ManifestArg,
    stage: Annotated[str, typer.Option("--stage", "-s", help="Stage whose metrics to print.")],
    as_json: Annotated[bool, typer.Option("--json", help="Exactly one JSON object.")] = False,
    episodes: Annotated[
        int | None,
        typer.Option(
            "--episodes",
            min=1,
            help="Re-evaluate the saved agents on this many fresh episodes (train only); "
            "appended to results.train.evaluations.",
        ),
    ] = None,
    seed_offset: Annotated[
        int | None,
        typer.Option(
            "--seed-offset", min=0, help="Episode seeds are K, K+1, ... (with --episodes)."
        ),
    ] = None,
    obstacle_height: Annotated[
        float | None,
        typer.Option("--obstacle-height", min=0.05, help="Evaluate at another box height (m)."),
    ] = None,
    video: Annotated[
        bool, typer.Option("--video", help="Film each controller's best episode.")
    ] = False,
) -> None:
    """Print a stage's metrics (results.<stage>.metrics), or re-evaluate its saved agents."""
    from pipeline.store import load_manifest
    from stages import STAGE_ORDER

    if stage not in STAGE_ORDER:
        raise StageError(f"unknown stage {stage!r}; stages: {', '.join(STAGE_ORDER)}")
    if episodes is not None or seed_offset is not None:
        _reevaluate(manifest, stage, episodes, seed_offset, obstacle_height, video, as_json)
        return
    if obstacle_height is not None or video:
        raise StageError("--obstacle-height and --video go with --episodes and --seed-offset")
    result = load_manifest(manifest).manifest.results.get(stage)
    if result is None:
        raise StageError(
            f"{manifest}: results.{stage} is missing: run "
            f"`arter run {manifest} --stage {stage}` first"
        )
    if result.status != "ok":
        raise Failed(f"{manifest}: results.{stage} is {result.status}: {result.error or ''}")
    if as_json:
        sys.stdout.write(json.dumps(result.metrics) + "\n")
        return
    if not result.metrics:
        typer.echo(f"{stage}: no metrics")
    for key, value in result.metrics.items():
        typer.echo(f"{key}: {json.dumps(value)}")


@app.command()
def episodes(
    manifest: ManifestArg,
    evaluation_id: Annotated[
        str | None,
        typer.Option("--evaluation", "-e", help="A re-evaluation's id (eval-1, ...)."),
    ] = None,
    seed_offset: Annotated[
        int | None,
        typer.Option("--seed-offset", min=0, help="The latest re-evaluation from seed K."),
    ] = None,
    obstacle_height: Annotated[
        float | None,
        typer.Option("--obstacle-height", min=0.05, help="...at this box height (m)."),
    ] = None,
    controllers: Annotated[
        list[str] | None,
        typer.Option("--controller", "-c", help="Only this controller (repeatable)."),
    ] = None,
    failed: Annotated[bool, typer.Option("--failed", help="Only the failed episodes.")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Exactly one JSON object.")] = False,
) -> None:
    """One re-evaluation's episodes: how each ended, where, and which options missed."""
    from pipeline.episodes import choose_evaluation, episode_rows, render_tables
    from pipeline.store import load_manifest
    from stages.evaluations import SETTINGS

    loaded = load_manifest(manifest)
    chosen = choose_evaluation(loaded, evaluation_id, seed_offset, obstacle_height)
    env = loaded.manifest.env
    rows = episode_rows(chosen, env.goal_x, controllers, failed)
    if as_json:
        settings = chosen.model_dump(mode="json", include=SETTINGS)
        payload = {"evaluation": settings, "episodes": [r.as_dict() for r in rows]}
        sys.stdout.write(json.dumps(payload) + "\n")
        return
    from rich.console import Console

    console = Console(width=None if sys.stdout.isatty() else 160)  # a pipe gets whole rows
    for part in render_tables(chosen, rows, env.goal_radius):
        console.print(part)


@app.command()
def report(
    manifest: ManifestArg,
    output: Annotated[
        Path | None,
        typer.Option("--output", "-o", help="Report folder; default: <run_dir>/report."),
    ] = None,
    sweep: Annotated[
        list[Path] | None,
        typer.Option(
            "--sweep",
            help="A sweep folder or finished manifest to compare in the page (repeatable).",
        ),
    ] = None,
    metric: Annotated[
        list[str] | None,
        typer.Option("--metric", help="What the sweep section compares (as arter compare's)."),
    ] = None,
) -> None:
    """Write the run as a static HTML page (index.html) that links the run's own files."""
    from pipeline.report.build import build_report
    from pipeline.report.comparison import DEFAULT_METRICS

    if metric and not sweep:
        raise StageError("--metric names what the --sweep section compares: give a --sweep")
    built = build_report(manifest, output, sweeps=sweep or (), metrics=metric or DEFAULT_METRICS)
    typer.echo(
        f"{built.index} ({built.folder_bytes / 1e6:.1f} MB; it links {built.linked} files of "
        f"the run, {built.linked_bytes / 1e6:.1f} MB)"
    )
    if built.missing:
        typer.echo(f"{len(built.missing)} things missing, listed at the top of the page")


def _reevaluate(
    manifest: Path,
    stage: str,
    episodes: int | None,
    seed_offset: int | None,
    obstacle_height: float | None,
    video: bool,
    as_json: bool,
) -> None:
    from pipeline.reevaluate import reevaluate_manifest

    if stage != "train":
        raise StageError("--episodes re-evaluates trained agents: use it with --stage train")
    if episodes is None or seed_offset is None:
        raise StageError("re-evaluation needs both --episodes N and --seed-offset K")
    log = (lambda _: None) if as_json else typer.echo
    evaluation = reevaluate_manifest(manifest, episodes, seed_offset, obstacle_height, video, log)
    if as_json:
        sys.stdout.write(json.dumps(evaluation.as_metrics()) + "\n")
        return
    typer.echo(
        f"{evaluation.id}: {episodes} episodes, seeds {seed_offset}..{seed_offset + episodes - 1}, "
        f"protocol {evaluation.protocol}, box {evaluation.obstacle_height} m"
    )
    for name, result in evaluation.controllers.items():
        s = result.summary
        typer.echo(
            f"{name}: goal {s.success_rate:.2f}, crossed {s.crossed_rate:.2f}, "
            f"falls {s.fall_rate:.2f}, progress {s.progress_mean:.2f}"
        )
        if s.failures_by_last_option and s.links:
            typer.echo(f"  missed the goal, by the option that ran last: {s.failure_line()}")
        if s.collision_parts:
            struck = ", ".join(f"{part} {n}" for part, n in sorted(s.collision_parts.items()))
            typer.echo(f"  struck the box (collisions): {struck}")
        if s.missed_episode_rate and s.goal_rate_after_miss is not None:
            typer.echo(
                f"  some option missed its termination in {s.missed_episode_rate:.2f} of the "
                f"episodes; goal in {s.goal_rate_after_miss:.2f} of those"
            )


@app.command("check-reward")
def check_reward(
    expression: Annotated[str, typer.Argument(help="A reward or termination expression.")],
) -> None:
    """Check a reward expression: prints `ok` and the features it uses, or why it is refused."""
    try:
        from stages.reward.expression import ExpressionError, check_expression
    except ImportError:
        raise StageError(
            "the reward expression checker (stages.reward.expression) is not installed"
        ) from None
    try:
        features = check_expression(expression)
    except ExpressionError as exc:
        raise StageError(f"invalid expression: {exc}") from None
    typer.echo("ok " + " ".join(features))


@app.command()
def run(
    manifest: ManifestArg,
    stage: Annotated[
        list[str] | None,
        typer.Option(
            "--stage", "-s", help="Run only this stage (repeatable); default: all configured."
        ),
    ] = None,
    force: Annotated[bool, typer.Option("--force", "-f", help="Rerun up-to-date stages.")] = False,
    wait: Annotated[bool, typer.Option("--wait", help="Wait for another run to end.")] = False,
    copy_to: Annotated[
        Path | None,
        typer.Option(
            "--copy-to",
            metavar="FILE",
            help="Leave MANIFEST untouched: run a working copy at FILE, which gets MANIFEST's "
            "config (its run_dir still naming the same run folder) and keeps its own results, "
            "so a second run skips up-to-date stages.",
        ),
    ] = None,
    ui: Annotated[
        bool,
        typer.Option(
            "--ui", help="Serve the Prefect UI for the run, and keep it up after it until Ctrl-C."
        ),
    ] = False,
) -> None:
    """Run the stages as Prefect flows; up-to-date stages are skipped unless --force."""
    from pipeline.execute import select_stages
    from pipeline.fingerprint import stage_states
    from pipeline.store import load_manifest, run_lock

    if copy_to is not None:
        from pipeline.working_copy import sync_working_copy

        sync_working_copy(manifest, copy_to, wait=wait)
        typer.echo(f"{manifest}: running its working copy {copy_to} (results go there)")
        manifest = copy_to
    loaded = load_manifest(manifest)  # bad input fails here, before any lock or server
    chosen = select_stages(loaded, stage)
    if not chosen:
        typer.echo(f"{manifest}: no stages configured; nothing to run")
        return
    with run_lock(manifest, wait=wait):
        loaded = load_manifest(manifest)
        chosen = select_stages(loaded, stage)
        states = {s.stage: s.state for s in stage_states(loaded.manifest, loaded.manifest_dir)}
        prefect_home = loaded.run_dir / ".prefect"
        if not force and all(states[s] == "up to date" for s in chosen):
            for s in chosen:
                typer.echo(f"{s}: up to date, skipped")
            if ui:
                _serve_ui(manifest, prefect_home)
            return
        _run_flows(manifest, chosen, force, prefect_home, ui)


def _run_flows(
    manifest: Path, chosen: list[str], force: bool, prefect_home: Path, ui: bool = False
) -> None:
    from contextlib import nullcontext

    from pipeline.server import LocalPrefectServer

    def import_flows() -> None:  # ~4 s of imports, done while the server starts
        import pipeline.flows  # noqa: F401

    with LocalPrefectServer(home=prefect_home, ui=ui, while_starting=import_flows) as server:
        if server.started:
            typer.echo(
                f"Prefect server for this run: {server.api_url} "
                f"(started in {server.startup_s:.1f} s)"
                + (f"; its UI: {server.ui_url}" if server.ui_url else "")
            )
        from prefect.settings import PREFECT_UI_URL, temporary_settings

        from pipeline.flows import drain_to_api, pipeline_flow

        # in this process too (Prefect read its settings when imported): links only to a UI
        links = (
            temporary_settings(updates={PREFECT_UI_URL: server.ui_url or ""})
            if server.started
            else nullcontext()
        )
        try:
            with links:
                state = pipeline_flow(str(manifest), stages=chosen, force=force, return_state=True)
        finally:
            if server.started:
                drain_to_api()
        if not state.is_failed():
            for name, outcome in state.result().items():
                typer.echo(f"{name}: {outcome}")
        if ui:
            _keep_serving(server)
        if state.is_failed():
            error: Any = state.result(raise_on_failure=False)
            raise Failed(str(error) if isinstance(error, BaseException) else "pipeline failed")


def _keep_serving(server: Any) -> None:
    """Keep the run's server and UI up until Ctrl-C (a server we did not start stays anyway)."""
    if not server.started:
        typer.echo(f"Prefect UI of the server in PREFECT_API_URL: {server.ui_url}")
        return
    typer.echo(f"Prefect UI: {server.ui_url} (Ctrl-C stops it)")
    if not server.serve_until_interrupted():
        _echo_err("arter: the Prefect server stopped by itself")


def _serve_ui(manifest: Path, prefect_home: Path, port: int | None = None) -> None:
    """A Prefect server with its UI on the run's own database, until Ctrl-C."""
    from pipeline.server import LocalPrefectServer

    if not (prefect_home / "prefect.db").is_file():
        raise StageError(
            f"{manifest}: no Prefect database in {prefect_home}: run `arter run {manifest}` first"
        )
    with LocalPrefectServer(home=prefect_home, ui=True, port=port, reuse_existing=False) as server:
        _keep_serving(server)


@app.command("ui")
def ui_command(
    manifest: ManifestArg,
    port: Annotated[
        int | None, typer.Option("--port", help="Port on 127.0.0.1; default: a free one.")
    ] = None,
) -> None:
    """Serve the Prefect UI on the run's own Prefect database (<run_dir>/.prefect) until Ctrl-C.

    It holds the manifest's run lock meanwhile: two servers on one database contend for it.
    """
    from pipeline.store import load_manifest, run_lock

    loaded = load_manifest(manifest)
    with run_lock(manifest):
        _serve_ui(manifest, loaded.run_dir / ".prefect", port)


def main(argv: list[str] | None = None) -> None:
    """Entry point: one line and a non-zero exit for every error, never a traceback."""
    debug = os.environ.get("ARTER_DEBUG") == "1"
    try:
        code = app(args=argv, prog_name="arter", standalone_mode=False)
        if isinstance(code, int) and code:
            sys.exit(code)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except SystemExit:
        raise
    except Failed as exc:
        if debug:
            raise
        _echo_err(f"arter: failed: {_one_line(exc)}")
        sys.exit(EXIT_FAILED)
    except ManifestError as exc:
        if debug:
            raise
        for line in exc.lines():
            _echo_err(line)
        sys.exit(EXIT_BAD_INPUT)
    except KeyboardInterrupt:
        _echo_err("arter: interrupted")
        sys.exit(130)
    except BaseException as exc:  # the CLI boundary: everything else is one line too
        if debug:
            raise
        if type(exc).__name__ == "Abort":  # typer's (vendored) click
            _echo_err("arter: aborted")
            sys.exit(130)
        if hasattr(exc, "format_message") and hasattr(exc, "exit_code"):  # a usage error
            message = _one_line(exc.format_message())
            if message:  # empty when the help was shown instead
                _echo_err(f"arter: {message} (see arter --help)")
            sys.exit(exc.exit_code or EXIT_BAD_INPUT)
        prefix = "arter: error" if isinstance(exc, StageError) else f"arter: {type(exc).__name__}"
        _echo_err(f"{prefix}: {_one_line(exc)}")
        sys.exit(EXIT_BAD_INPUT if isinstance(exc, (StageError, OSError)) else EXIT_FAILED)


def _one_line(value: object) -> str:
    return " ".join(str(value).split())


from pipeline.cli_experiments import register as _register_experiments  # noqa: E402  (after app)

_register_experiments(app)
