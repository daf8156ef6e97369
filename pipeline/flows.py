"""The Prefect flows: one per stage, and ``pipeline_flow`` running chosen stages in order.

Flow parameters are the manifest path (plus which stages and whether to force): the flows
read everything else from the file, so a flow run started from the Prefect UI or a
deployment does exactly what ``arter run`` does. A stage flow wraps
:func:`pipeline.execute.run_stage`; the backend's ``ctx.map`` becomes a Prefect task mapped
over the items on the task runner the manifest's ``runner`` names, started on first use.
Flow runs are named ``<manifest name>-<stage>`` and tagged ``manifest:<name>`` and
``stage:<stage>``; a stage that ran publishes its tables as Prefect artifacts
(:mod:`pipeline.prefect_artifacts`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from prefect import flow, get_run_logger, task, unmapped
from prefect.cache_policies import NO_CACHE
from prefect.context import get_run_context
from prefect.task_runners import TaskRunner

from pipeline.errors import ManifestError
from pipeline.execute import StageOutcome, run_stage, select_stages
from pipeline.manifest import RunnerConfig
from pipeline.orphans import watch_parent
from pipeline.runners import build_task_runner
from pipeline.store import load_manifest, read_raw
from stages.base import ResultCallback, StageError


@task(name="stage-item", cache_policy=NO_CACHE, persist_result=False)
def run_item(fn: Callable[[Any], Any], item: Any) -> Any:
    """One unit of a stage's per-item work (a demo, a node, an option)."""
    watch_parent()  # a worker whose run died stops too (pipeline.orphans)
    return fn(item)


class RunnerMap:
    """``ctx.map`` for a stage flow: maps :func:`run_item` over items on the task runner."""

    def __init__(self, runner: RunnerConfig) -> None:
        self.config = runner
        self._runner: TaskRunner[Any] | None = None

    def __call__(
        self,
        fn: Callable[[Any], Any],
        items: Sequence[Any],
        /,
        on_result: ResultCallback | None = None,
    ) -> list[Any]:
        items = list(items)
        if not items:
            return []
        if self._runner is None:
            self._runner = build_task_runner(self.config)
            self._runner.__enter__()
        futures = self._runner.map(run_item, {"fn": unmapped(fn), "item": items})
        results = []
        for index, future in enumerate(futures):  # in item order, each as soon as it is done
            results.append(future.result())
            if on_result is not None:
                on_result(index, results[-1])
        return results

    def close(self) -> None:
        if self._runner is not None:
            runner, self._runner = self._runner, None
            runner.__exit__(None, None, None)


class StageFailed(StageError):
    """Raised by a stage flow after the failure is recorded, so Prefect marks the run failed."""


def manifest_label(manifest_path: str) -> str:
    """The manifest's ``name`` (the file's stem when it cannot be read): names flow runs."""
    try:
        name = read_raw(Path(manifest_path)).get("name")
    except ManifestError:
        name = None
    return name if isinstance(name, str) and name else Path(manifest_path).stem


def flow_run_name() -> str:
    """``<manifest name>-<flow>``, e.g. ``stepping-train`` (Prefect calls it at run start)."""
    from prefect.runtime import flow_run

    return f"{manifest_label(str(flow_run.parameters['manifest_path']))}-{flow_run.flow_name}"


def run_tags(manifest_name: str, stage: str) -> list[str]:
    return [f"manifest:{manifest_name}", f"stage:{stage}"]


def _tag_flow_run(flow_run: Any, tags: list[str], log: Callable[[str], None]) -> None:
    """Add ``tags`` to the running flow run (a deployment's own tags are kept); a failure
    is logged, the stage runs all the same."""
    from prefect.client.orchestration import get_client

    try:
        with get_client(sync_client=True) as client:
            client.update_flow_run(flow_run.id, tags=sorted({*flow_run.tags, *tags}))
    except Exception as exc:  # noqa: BLE001  (tags label the run, the work does not need them)
        log(f"flow run not tagged: {type(exc).__name__}: {exc}")


def _publish(manifest_path: str, stage: str, log: Callable[[str], None]) -> None:
    """The stage's Prefect artifacts; a failure to publish is logged, the result stands."""
    from pipeline.prefect_artifacts import publish_stage_artifacts

    try:
        keys = publish_stage_artifacts(load_manifest(manifest_path).manifest, stage)
    except Exception as exc:  # noqa: BLE001  (the stage's result is recorded already)
        log(f"{stage}: Prefect artifacts not published: {type(exc).__name__}: {exc}")
    else:
        log(f"{stage}: Prefect artifacts {', '.join(keys)}")


def _stage_flow_body(stage: str, manifest_path: str, force: bool) -> str:
    logger = get_run_logger()
    loaded = load_manifest(manifest_path)
    mapper = RunnerMap(loaded.manifest.runner)
    flow_run = get_run_context().flow_run  # type: ignore[union-attr]
    assert flow_run is not None
    _tag_flow_run(flow_run, run_tags(loaded.manifest.name, stage), logger.warning)
    try:
        outcome = run_stage(
            Path(manifest_path),
            stage,
            force=force,
            map_fn=mapper,
            log=logger.info,
            flow_run_id=str(flow_run.id),
        )
    finally:
        mapper.close()
    if outcome.status == "ok":
        _publish(manifest_path, stage, logger.info)
    if outcome.status == "failed":
        raise StageFailed(f"stage {stage!r} failed: {outcome.message}")
    return outcome.status


@flow(name="record", log_prints=True, flow_run_name=flow_run_name)
def record_flow(manifest_path: str, force: bool = False) -> str:
    """Record demonstrations (results.record)."""
    return _stage_flow_body("record", manifest_path, force)


@flow(name="segment", log_prints=True, flow_run_name=flow_run_name)
def segment_flow(manifest_path: str, force: bool = False) -> str:
    """Build segment trees per demonstration (results.segment)."""
    return _stage_flow_body("segment", manifest_path, force)


@flow(name="annotate", log_prints=True, flow_run_name=flow_run_name)
def annotate_flow(manifest_path: str, force: bool = False) -> str:
    """Describe every segment node (node.annotation)."""
    return _stage_flow_body("annotate", manifest_path, force)


@flow(name="reward", log_prints=True, flow_run_name=flow_run_name)
def reward_flow(manifest_path: str, force: bool = False) -> str:
    """Write a reward and termination per leaf node (node.reward)."""
    return _stage_flow_body("reward", manifest_path, force)


@flow(name="train", log_prints=True, flow_run_name=flow_run_name)
def train_flow(manifest_path: str, force: bool = False) -> str:
    """Train options and the high-level policy (node.option, results.train)."""
    return _stage_flow_body("train", manifest_path, force)


STAGE_FLOWS = {
    "record": record_flow,
    "segment": segment_flow,
    "annotate": annotate_flow,
    "reward": reward_flow,
    "train": train_flow,
}


@flow(name="pipeline", flow_run_name=flow_run_name)
def pipeline_flow(
    manifest_path: str, stages: list[str] | None = None, force: bool = False
) -> dict[str, str]:
    """Run the chosen stages (default: all configured) in order, each as a subflow.

    Stops at the first failing stage; the flow run then fails with that stage's error.
    """
    loaded = load_manifest(manifest_path)
    flow_run = get_run_context().flow_run  # type: ignore[union-attr]
    assert flow_run is not None
    _tag_flow_run(flow_run, run_tags(loaded.manifest.name, "pipeline"), get_run_logger().warning)
    chosen = select_stages(loaded, stages)
    outcomes: dict[str, str] = {}
    for stage in chosen:
        state = STAGE_FLOWS[stage](manifest_path, force=force, return_state=True)
        if state.is_failed():
            error = state.result(raise_on_failure=False)
            raise StageFailed(str(error)) if not isinstance(error, StageError) else error
        outcomes[stage] = state.result()
    return outcomes


def drain_to_api() -> None:
    """Send buffered logs and events to the API now, before ``arter run`` stops its server."""
    import inspect

    from prefect.events.worker import EventsWorker
    from prefect.logging.handlers import APILogWorker
    from prefect.utilities.asyncutils import run_coro_as_sync

    async def drain() -> None:
        try:
            pending = APILogWorker.instance().drain()
            if inspect.isawaitable(pending):
                await pending
        except RuntimeError:  # the log worker never started
            pass
        events = EventsWorker.drain_all()
        if inspect.isawaitable(events):
            await events

    run_coro_as_sync(drain())


__all__ = ["STAGE_FLOWS", "StageOutcome", "drain_to_api", "pipeline_flow", "run_item"] + [
    f"{s}_flow" for s in STAGE_FLOWS
]
