"""Which recorded demonstration is the reference one, shared by the reward and train stages.

Owns :func:`reference_demo` (a named demo, else the first success at the env's obstacle
height) and the one test of "the same box" (:func:`same_height`). The train stage starts its
options and evaluations from this demo's states; the LLM reward backend, with ``scope:
reference``, rewards the leaves of the same demo, so both stages must make the same choice.
Errors name the stage that asked (``ctx.stage``).
"""

from __future__ import annotations

from stages.base import StageContext, StageError
from stages.types import DemoRecord, RecordData

#: Two obstacle heights within this (m) are the same box.
HEIGHT_TOLERANCE = 1e-6


def same_height(demo: DemoRecord, height: float) -> bool:
    """Whether ``demo`` was recorded with a box of ``height`` metres."""
    return abs(float(demo.obstacle_height) - height) <= HEIGHT_TOLERANCE


def reference_demo(ctx: StageContext, demo_id: str | None) -> DemoRecord:
    """The chosen demo's record (default: the first successful one at the env's height).

    Its saved states are replayed in the manifest's env, so the demo must have been recorded
    with the same obstacle: a state from a 1.2 m sweep demo would put the robot against a
    box that is not there.
    """
    demos = ctx.upstream(RecordData).demos
    height = float(ctx.env_config.obstacle.height)
    if demo_id is not None:
        for demo in demos:
            if demo.demo_id == demo_id:
                if not same_height(demo, height):
                    raise StageError(
                        f"{ctx.stage}: demo {demo_id} was recorded at obstacle height "
                        f"{demo.obstacle_height} m, the env's is {height} m"
                    )
                return demo
        raise StageError(
            f"{ctx.stage}: demo_id {demo_id!r} is not among the recorded demos "
            f"({', '.join(d.demo_id for d in demos) or 'none'})"
        )
    for demo in demos:
        if demo.success and same_height(demo, height):
            return demo
    raise StageError(
        f"{ctx.stage}: no successful demonstration at the env's obstacle height ({height} m) "
        "in results.record; set demo_id or record again"
    )
