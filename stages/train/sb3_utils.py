"""Stable-Baselines3 helpers shared by the train backends.

Owns: checkpointing and resuming an interrupted training (atomic zips named by step count),
recording learning curves from the Monitor's episode infos, warm-starting an actor-critic
policy by behaviour cloning on demonstration pairs (and fitting its critic on returns),
single-threaded deterministic workers, and the curve PNGs.
"""

from __future__ import annotations

import os
import random
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback

CHECKPOINT_PATTERN = re.compile(r"^ckpt_(\d+)\.zip$")


def seed_worker(seed: int, threads: int = 1) -> None:
    """Make a training worker deterministic and polite: one torch thread, seeded RNGs.

    Identical seeds then give identical results whether options train one after another or
    in a process pool (the concurrency benchmark checks this).
    """
    torch.set_num_threads(threads)
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


# --------------------------------------------------------------------------- checkpoints


def silence_logger(model: Any, tensorboard_dir: str | Path | None = None) -> Any:
    """Without a TensorBoard folder, give ``model`` a logger with no outputs.

    SB3's default (``configure_logger`` with no folder) creates an empty
    ``/tmp/SB3-<time>`` folder on every ``learn()``: hundreds of them per pipeline run.
    """
    if tensorboard_dir is None:
        from stable_baselines3.common.logger import Logger

        model.set_logger(Logger(folder=None, output_formats=[]))
    return model


def latest_checkpoint(directory: Path) -> tuple[Path, int] | None:
    """The checkpoint with the most env steps in ``directory``, as (path, steps)."""
    if not directory.is_dir():
        return None
    found = []
    for path in directory.iterdir():
        match = CHECKPOINT_PATTERN.match(path.name)
        if match:
            found.append((int(match.group(1)), path))
    if not found:
        return None
    steps, path = max(found)
    return path, steps


def save_atomically(model: Any, path: Path) -> None:
    """``model.save`` to a temporary zip then rename, so a kill never leaves half a zip."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.zip")
    model.save(str(tmp))
    os.replace(tmp, path)


class CheckpointResumeCallback(BaseCallback):
    """Saves ``ckpt_<env steps>.zip`` every ``every`` env steps, keeping the last ``keep``.

    It saves at the start of a rollout, i.e. after the previous update finished, so that a
    resumed model continues from a complete update (no half-used rollout is lost).
    """

    def __init__(self, directory: Path, every: int, keep: int = 2) -> None:
        super().__init__()
        self.directory = Path(directory)
        self.every = every
        self.keep = keep
        self._last_saved = 0

    def _on_training_start(self) -> None:
        self._last_saved = self.num_timesteps

    def _on_rollout_start(self) -> None:
        if self.num_timesteps - self._last_saved >= self.every:
            self.save()

    def _on_step(self) -> bool:
        return True

    def save(self) -> Path:
        path = self.directory / f"ckpt_{self.num_timesteps}.zip"
        save_atomically(self.model, path)
        self._last_saved = self.num_timesteps
        old = sorted(
            (int(m.group(1)), p)
            for p in self.directory.iterdir()
            if (m := CHECKPOINT_PATTERN.match(p.name))
        )
        for _, stale in old[: -self.keep]:
            stale.unlink(missing_ok=True)
        return path


# --------------------------------------------------------------------------- curves


class CurveRecorder(BaseCallback):
    """Collects one row per finished episode: env steps, return, length, success.

    Reads the ``episode`` entry SB3's Monitor adds and the ``is_success`` flag our envs set,
    so the curve is the training episodes' own outcome (no extra env steps).
    """

    def __init__(self, offset: int = 0) -> None:
        super().__init__()
        self.offset = offset
        self.rows: list[dict[str, float]] = []

    def _on_step(self) -> bool:
        for info in self.locals.get("infos", []):
            episode = info.get("episode")
            if episode is not None:
                self.rows.append(
                    {
                        "steps": float(self.offset + self.num_timesteps),
                        "return": float(episode["r"]),
                        "length": float(episode["l"]),
                        "success": float(bool(info.get("is_success", False))),
                    }
                )
        return True


class StopAfterSteps(BaseCallback):
    """Raises after ``steps`` env steps: simulates an interrupted training in tests."""

    def __init__(self, steps: int) -> None:
        super().__init__()
        self.steps = steps

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.steps:
            raise KeyboardInterrupt(f"interrupted at {self.num_timesteps} env steps")
        return True


# --------------------------------------------------------------------------- warm start


def minibatch_fit(
    params: list[Any],
    n: int,
    batch_loss: Any,
    *,
    epochs: int,
    batch_size: int,
    learning_rate: float,
    seed: int,
) -> float:
    """Adam on ``params`` over shuffled minibatches of ``n`` samples; ``batch_loss(idx)`` is
    the mean loss of those sample indices. Returns the last epoch's mean loss (the warm
    starts' one training loop: behaviour cloning, the critic, the high level's clone)."""
    optimiser = torch.optim.Adam(params, lr=learning_rate)
    generator = torch.Generator().manual_seed(seed)
    loss_value = float("nan")
    for _ in range(epochs):
        order = torch.randperm(n, generator=generator)
        total = 0.0
        for start in range(0, n, batch_size):
            idx = order[start : start + batch_size]
            loss = batch_loss(idx)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += loss.item() * len(idx)
        loss_value = total / n
    return loss_value


def behaviour_clone(
    policy: Any,
    observations: np.ndarray,
    actions: np.ndarray,
    *,
    epochs: int,
    batch_size: int,
    learning_rate: float,
    seed: int,
    log_std: float | None = None,
) -> float:
    """Fit the actor's mean to demonstration actions (MSE); returns the final mean loss.

    Only the actor path (features, ``mlp_extractor`` policy branch, ``action_net``) is
    optimised. ``log_std`` then sets the Gaussian's spread so that PPO explores close to
    the demonstration instead of drowning it in unit noise.
    """
    obs = torch.as_tensor(np.asarray(observations, dtype=np.float32), device=policy.device)
    target = torch.as_tensor(np.clip(actions, -1.0, 1.0).astype(np.float32), device=policy.device)
    if len(obs) != len(target) or len(obs) == 0:
        raise ValueError(
            f"behaviour cloning needs matching, non-empty pairs: {len(obs)} vs {len(target)}"
        )
    params = [
        p for name, p in policy.named_parameters() if not is_critic(name) and name != "log_std"
    ]

    def batch_loss(idx: torch.Tensor) -> torch.Tensor:
        mean = policy.get_distribution(obs[idx]).distribution.mean
        return torch.mean((mean - target[idx]) ** 2)

    policy.set_training_mode(True)
    loss_value = minibatch_fit(
        params,
        len(obs),
        batch_loss,
        epochs=epochs,
        batch_size=batch_size,
        learning_rate=learning_rate,
        seed=seed,
    )
    policy.set_training_mode(False)
    if log_std is not None and hasattr(policy, "log_std"):
        with torch.no_grad():
            policy.log_std.fill_(log_std)
    return loss_value


def fit_value(
    policy: Any,
    observations: np.ndarray,
    returns: np.ndarray,
    *,
    epochs: int,
    batch_size: int,
    learning_rate: float,
    seed: int,
) -> float:
    """Fit the critic to discounted returns of the cloned actor's rollouts (MSE).

    A critic that starts at zero gives PPO huge, noisy advantages on its first update,
    which is what wrecks a cloned actor; fitting it first keeps the first updates small.
    """
    obs = torch.as_tensor(np.asarray(observations, dtype=np.float32), device=policy.device)
    target = torch.as_tensor(np.asarray(returns, dtype=np.float32), device=policy.device)
    params = [p for name, p in policy.named_parameters() if is_critic(name)]

    def batch_loss(idx: torch.Tensor) -> torch.Tensor:
        return torch.mean((policy.predict_values(obs[idx]).flatten() - target[idx]) ** 2)

    return minibatch_fit(
        params,
        len(obs),
        batch_loss,
        epochs=epochs,
        batch_size=batch_size,
        learning_rate=learning_rate,
        seed=seed,
    )


def is_critic(parameter_name: str) -> bool:
    return parameter_name.startswith(
        ("value_net", "mlp_extractor.value_net", "vf_features_extractor")
    )


def discounted_returns(rewards: Sequence[float], gamma: float) -> np.ndarray:
    out = np.zeros(len(rewards), dtype=np.float64)
    running = 0.0
    for i in range(len(rewards) - 1, -1, -1):
        running = rewards[i] + gamma * running
        out[i] = running
    return out


# --------------------------------------------------------------------------- plots


def plot_curves(
    curves: dict[str, list[dict[str, float]]],
    path: Path,
    title: str,
    key: str = "return",
    x_label: str = "env steps",
) -> Path:
    """One line per named curve (``key`` against the rows' ``steps``, smoothed), saved as a
    PNG; ``x_label`` says what a step is (a semi-MDP's step is a whole option)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4), dpi=100)
    for name, rows in curves.items():
        if not rows:
            continue
        steps = np.array([r["steps"] for r in rows])
        values = np.array([r[key] for r in rows])
        window = max(1, len(values) // 10)
        smooth = np.convolve(values, np.ones(window) / window, mode="valid")
        ax.plot(steps[window - 1 :], smooth, label=name)
    ax.set_xlabel(x_label)
    ax.set_ylabel(key)
    ax.set_title(title)
    if len(curves) <= 12:
        ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path
