"""The ``ppo`` train backend: the flat baseline, SB3 PPO on the env's task reward.

Owns: :func:`train_ppo` (vectorized envs from the manifest's env section, episodes from the
reference demo's first state or the env's own reset, TensorBoard logs, a progress bar,
checkpoints every N env steps and resuming from the last one after an interruption) and
:class:`PpoBackend`, which trains, evaluates on the full task (shared evaluation) and
reports. The ``options`` backend calls :func:`train_ppo` for its same-budget baseline.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from stages.base import StageContext, StageError, StageOutput
from stages.reference_demo import reference_demo
from stages.seeding import stream_seed, stream_seeds
from stages.train.config import PpoHyperparams, PpoTrainConfig
from stages.train.demos import load_demo_states
from stages.types import TrainData

CURVE_FILE = "curve.json"  # beside the checkpoints: the episode curve up to the last one


@dataclass
class PpoRun:
    """What :func:`train_ppo` produced."""

    model: Any
    policy_path: Path
    curve: list[dict[str, float]]
    env_steps: int
    resumed_from: int | None
    checkpoints: Path
    tensorboard: Path | None = None
    extra: dict[str, Any] = field(default_factory=dict)


def train_ppo(
    env_config: dict[str, Any],
    out_dir: Path,
    *,
    total_timesteps: int,
    hyperparams: PpoHyperparams,
    seed: int,
    n_envs: int = 1,
    vec_env: str = "dummy",
    start_states: np.ndarray | None = None,
    position_noise: float = 0.01,
    velocity_noise: float = 0.01,
    checkpoint_every: int = 5_000,
    resume: bool = True,
    progress_bar: bool = False,
    tensorboard: bool = True,
    extra_callbacks: tuple = (),
    env_factory: str | None = None,
) -> PpoRun:
    """Train (or resume) flat PPO; the final policy is ``out_dir/ppo.zip``.

    ``total_timesteps`` counts env steps over all envs. With ``resume`` and a checkpoint in
    ``out_dir/checkpoints``, training continues from its step count with its weights,
    optimiser state and curve so far; only the remaining steps are run.
    """
    from stages.train.sb3_utils import save_atomically, silence_logger

    out_dir.mkdir(parents=True, exist_ok=True)
    ckpt_dir = out_dir / "checkpoints"
    tb_dir = out_dir / "tensorboard" if tensorboard else None
    # what each env starts from: StartStateEnv's arguments (env_factory aside)
    task = {
        "env_config": env_config,
        "start_states": start_states,
        "position_noise": position_noise,
        "velocity_noise": velocity_noise,
    }
    envs = _make_envs(task, env_factory, n_envs, seed, vec_env)
    try:
        # A checkpoint is only resumed by the same training: other budgets, settings or
        # starts (a rerun with a new config) start over instead of silently reusing old
        # weights.
        signature = _training_signature(task, total_timesteps, hyperparams, seed, n_envs)
        _discard_other_training(ckpt_dir, signature)
        model, curve_rows, resumed_from = _resume_or_create(
            envs, ckpt_dir, tb_dir, hyperparams, seed, resume
        )
        silence_logger(model, tb_dir)
        start_steps = int(model.num_timesteps)
        curve_rows = _learn_with_checkpoints(
            model,
            ckpt_dir,
            curve_rows,
            total_timesteps - start_steps,
            checkpoint_every,
            resumed=resumed_from is not None,
            progress_bar=progress_bar,
            extra_callbacks=extra_callbacks,
        )
    finally:
        envs.close()
    policy_path = out_dir / "ppo.zip"
    save_atomically(model, policy_path)
    return PpoRun(
        model,
        policy_path,
        curve_rows,
        int(model.num_timesteps) - start_steps,
        resumed_from,
        ckpt_dir,
        tb_dir,
    )


def _make_envs(
    task: dict[str, Any], env_factory: str | None, n_envs: int, seed: int, vec_env: str
) -> Any:
    """``n_envs`` seeded task envs (StartStateEnv over ``task``) in a Dummy or Subproc
    VecEnv, each in a Monitor that also records ``is_success``."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from stages.train.option_env import StartStateEnv

    return make_vec_env(
        StartStateEnv,
        n_envs=n_envs,
        seed=seed,
        env_kwargs={**task, "env_factory": env_factory},
        vec_env_cls=SubprocVecEnv if vec_env == "subproc" else DummyVecEnv,
        monitor_kwargs={"info_keywords": ("is_success",)},
    )


def _discard_other_training(ckpt_dir: Path, signature: str) -> None:
    """Empty ``ckpt_dir`` unless its checkpoints were made by the training ``signature``
    names, then record that signature there."""
    signature_file = ckpt_dir / "signature.txt"
    if ckpt_dir.is_dir() and (
        not signature_file.exists() or signature_file.read_text() != signature
    ):
        for stale in ckpt_dir.iterdir():
            stale.unlink()
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    signature_file.write_text(signature)


def _resume_or_create(
    envs: Any,
    ckpt_dir: Path,
    tb_dir: Path | None,
    hyperparams: PpoHyperparams,
    seed: int,
    resume: bool,
) -> tuple[Any, list[dict[str, float]], int | None]:
    """The latest checkpoint's model (reseeded for its step count) and its curve so far, or
    a fresh model; with the step count resumed from (None for a fresh one)."""
    from stable_baselines3 import PPO

    from stages.train.sb3_utils import latest_checkpoint

    tensorboard_log = None if tb_dir is None else str(tb_dir)
    latest = latest_checkpoint(ckpt_dir) if resume else None
    if latest is None:
        model = PPO(
            "MlpPolicy",
            envs,
            seed=seed,
            device="cpu",
            verbose=0,
            tensorboard_log=tensorboard_log,
            **hyperparams.sb3_kwargs(),
        )
        return model, [], None
    path, _steps = latest
    model = PPO.load(str(path), env=envs, device="cpu", tensorboard_log=tensorboard_log)
    model.set_random_seed(stream_seed(seed, "resumed_at", int(model.num_timesteps)))
    curve_file = ckpt_dir / CURVE_FILE
    curve_rows: list[dict[str, float]] = []
    if curve_file.exists():
        curve_rows = [
            r for r in json.loads(curve_file.read_text()) if r["steps"] <= model.num_timesteps
        ]
    return model, curve_rows, int(model.num_timesteps)


def _learn_with_checkpoints(
    model: Any,
    ckpt_dir: Path,
    curve_rows: list[dict[str, float]],
    remaining: int,
    checkpoint_every: int,
    *,
    resumed: bool,
    progress_bar: bool,
    extra_callbacks: tuple,
) -> list[dict[str, float]]:
    """Run the ``remaining`` env steps (if any) with a checkpoint every ``checkpoint_every``
    and at the end, each saved with the curve so far; returns the whole curve."""
    from stable_baselines3.common.callbacks import CallbackList

    from stages.train.sb3_utils import CheckpointResumeCallback, CurveRecorder

    curve = CurveRecorder()
    curve.rows = curve_rows
    curve_file = ckpt_dir / CURVE_FILE

    class _SavingCheckpoints(CheckpointResumeCallback):
        def save(self) -> Path:  # the curve so far travels with each checkpoint
            path = super().save()
            curve_file.write_text(json.dumps(curve.rows))
            return path

    checkpoints = _SavingCheckpoints(ckpt_dir, checkpoint_every)
    if remaining > 0:
        model.learn(
            total_timesteps=remaining,
            callback=CallbackList([checkpoints, curve, *extra_callbacks]),
            reset_num_timesteps=not resumed,
            progress_bar=progress_bar,
            tb_log_name="ppo",
        )
        checkpoints.save()
    return curve.rows


def _training_signature(
    task: dict[str, Any],
    total_timesteps: int,
    hyperparams: PpoHyperparams,
    seed: int,
    n_envs: int,
) -> str:
    """A hash of everything that shapes the training a checkpoint belongs to."""
    import hashlib

    h = hashlib.sha256(
        json.dumps(
            {
                "env": task["env_config"],
                "total": total_timesteps,
                "hyper": hyperparams.model_dump(),
                "seed": seed,
                "n_envs": n_envs,
                "noise": [task["position_noise"], task["velocity_noise"]],
            },
            sort_keys=True,
            default=str,
        ).encode()
    )
    if task["start_states"] is not None:
        h.update(np.ascontiguousarray(task["start_states"], dtype=np.float64).tobytes())
    return h.hexdigest()


class PpoBackend:
    """Flat PPO on the task reward, evaluated on the full task."""

    name = "ppo"
    version = "1"

    def __init__(self, config: PpoTrainConfig) -> None:
        self.config = config

    def load_controllers(self, ctx: StageContext, env_config: dict[str, Any]) -> dict[str, Any]:
        """The trained flat policy (``policy`` artifact)."""
        from stable_baselines3 import PPO

        from stages.train.evaluation import PolicyController

        path = ctx.abs(ctx.results["train"].artifacts["policy"])
        if not path.is_file():
            raise StageError(f"evaluate: the ppo policy {ctx.rel(path)} is missing")
        return {"ppo": PolicyController(PPO.load(str(path), device="cpu"))}

    def run(self, ctx: StageContext) -> StageOutput:
        from stages.train.evaluation import PolicyController, evaluate_controller
        from stages.train.sb3_utils import plot_curves, seed_worker

        cfg = self.config
        seed_worker(ctx.seed, threads=1)
        env_config = ctx.env_config.model_dump()
        start_states = None
        if cfg.start == "demo":
            demo = reference_demo(ctx, cfg.demo_id)
            start_states = load_demo_states(ctx, demo)[:1]
        out_dir = ctx.stage_dir / "ppo"
        train_seed = stream_seed(ctx.seed, "ppo_training")
        run = train_ppo(
            env_config,
            out_dir,
            total_timesteps=cfg.total_timesteps,
            hyperparams=cfg.hyperparams,
            seed=train_seed,
            n_envs=cfg.n_envs,
            vec_env=cfg.vec_env,
            start_states=start_states,
            position_noise=cfg.evaluation.start_noise,
            velocity_noise=cfg.evaluation.start_noise,
            checkpoint_every=cfg.checkpoint_every,
            resume=cfg.resume,
            progress_bar=cfg.progress_bar,
            tensorboard=cfg.tensorboard,
        )
        if run.resumed_from is not None:
            ctx.log(f"ppo: resumed from the checkpoint at {run.resumed_from} env steps")
        seeds = stream_seeds(ctx.seed, "task_evaluation", cfg.evaluation.episodes)
        result = evaluate_controller(
            env_config,
            start_states,
            PolicyController(run.model),
            cfg.evaluation,
            seeds,
            out_dir / "best_episode.mp4",
        )
        curves_png = plot_curves(
            {"ppo": run.curve}, out_dir / "curves.png", "flat PPO: episode return"
        )
        (out_dir / "evaluation.json").write_text(json.dumps(result, indent=1, default=float))
        summary = result["summary"]
        artifacts = {
            "policy": ctx.rel(run.policy_path),
            "curves": ctx.rel(curves_png),
            "evaluation": ctx.rel(out_dir / "evaluation.json"),
        }
        if run.tensorboard is not None:
            artifacts["tensorboard"] = ctx.rel(run.tensorboard)
        if result["video"]:
            artifacts["best_episode"] = ctx.rel(result["video"])
        return StageOutput(
            data=TrainData(
                env_steps=cfg.total_timesteps,
                resumed_from=run.resumed_from,
                # SB3 seeds env i with seed + i
                episode_seeds=sorted({*range(train_seed, train_seed + cfg.n_envs), *seeds}),
            ),
            metrics={
                "task_success": {"ppo": summary["success_rate"]},
                "ppo": summary,
                "env_steps": {"ppo": cfg.total_timesteps},
            },
            artifacts=artifacts,
        )
