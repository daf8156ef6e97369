"""Resuming an interrupted options training where it stopped.

Owns the ``train/options/progress/`` folder of a run: a signature of everything the
training depends on (its config, its seed, the env, each planned option's reward,
termination, start states and cloning data), each first-pass option's result as it
finishes (the worker writes it last, so a result on disk means a finished job), and each
finished chain pass (its link rates, rollout steps and the start pools it left behind).
A rerun with the same signature reloads what is there and trains only what is not; any
other signature clears the folder. Every job is seeded on its own, so a resumed run ends
with the same numbers as an uninterrupted one.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from stages.train.option_plan import OptionPlan, OptionsRun
from stages.train.option_training import OptionTrainingResult, write_text_atomically


def _signature(run: OptionsRun) -> str:
    h = hashlib.sha256()
    h.update(json.dumps(run.config.model_dump(mode="json"), sort_keys=True).encode())
    h.update(json.dumps(run.env_config, sort_keys=True, default=str).encode())
    h.update(str(run.seeds.stage).encode())
    for p in run.plan.options:
        spec = p.spec
        h.update(f"{p.node.id}|{spec.reward}|{spec.termination}|{spec.step_limit}".encode())
        for array in (spec.start_states, p.bc_observations, p.bc_actions, spec.action_mask):
            if array is not None:
                h.update(np.ascontiguousarray(array, dtype=np.float64).tobytes())
    return h.hexdigest()


class ResumeState:
    """What an options run has already finished, on disk."""

    def __init__(self, run: OptionsRun) -> None:
        self.folder = run.out_dir / "progress"
        signature = _signature(run)
        marker = self.folder / "signature.txt"
        if self.folder.is_dir() and (not marker.exists() or marker.read_text() != signature):
            shutil.rmtree(self.folder)  # another training's progress: start over
        self.folder.mkdir(parents=True, exist_ok=True)
        marker.write_text(signature)

    def clear(self) -> None:
        """Forget the progress once the training has finished: a later run of the stage
        (forced, or with the same settings after its results were deleted) trains anew
        instead of taking every job from the finished run's files."""
        shutil.rmtree(self.folder, ignore_errors=True)

    # --------------------------------------------------------------- per option, per pass
    def result_file(self, node_id: str, tag: str) -> Path:
        return self.folder / tag / f"{node_id}.json"

    def finished(self, node_id: str, tag: str) -> OptionTrainingResult | None:
        """The stored result of one option's pass, if the job finished and its policy is there."""
        path = self.result_file(node_id, tag)
        if not path.is_file():
            return None
        result = OptionTrainingResult.from_json(path.read_text())
        return result if Path(result.policy).is_file() else None

    # --------------------------------------------------------------- whole chain passes
    def _pass_file(self, chain_pass: int) -> Path:
        return self.folder / f"chain{chain_pass}.json"

    def save_pass(self, run: OptionsRun, chain_pass: int, rollout_steps: int) -> None:
        """Record a finished chain pass: its summary and every option's start pool after it."""
        pools = {
            p.node.id: p.spec.chain_states
            for p in run.plan.options
            if p.spec.chain_states is not None
        }
        np.savez_compressed(self.folder / f"chain{chain_pass}_pools.npz", **pools)
        demo_fraction = {p.node.id: p.spec.demo_fraction for p in run.plan.options}
        record = {
            "summary": run.chain_passes[-1],
            "rollout_steps": rollout_steps,
            "demo_fraction": demo_fraction,
        }
        write_text_atomically(self._pass_file(chain_pass), json.dumps(record))

    def load_pass(self, run: OptionsRun, chain_pass: int) -> bool:
        """Restore a finished chain pass into ``run`` (False when it did not finish)."""
        path = self._pass_file(chain_pass)
        pools_path = self.folder / f"chain{chain_pass}_pools.npz"
        if not (path.is_file() and pools_path.is_file()):
            return False
        results = {
            p.node.id: self.finished(p.node.id, f"chain{chain_pass}") for p in run.plan.options[1:]
        }
        record: dict[str, Any] = json.loads(path.read_text())
        with np.load(pools_path) as pools:
            states = {k: np.asarray(pools[k]) for k in pools.files}
        for p in run.plan.options:
            if p.node.id in states:
                p.spec = replace(
                    p.spec,
                    chain_states=states[p.node.id],
                    demo_fraction=record["demo_fraction"][p.node.id],
                )
            result = results.get(p.node.id)
            if result is not None:
                run.seeds.option_pass(p.index, chain_pass)  # handed out to that job
                p.record(result)
        run.chain_passes.append(record["summary"])
        run.chain_steps += int(record["rollout_steps"])
        return True


def restore(plan: OptionPlan, result: OptionTrainingResult | None) -> bool:
    """Give ``plan`` a stored result (True), or say there is none (False)."""
    if result is None:
        return False
    plan.record(result)
    return True
