"""The learned high level's warm start and its choice between warm start and fine-tuning.

Owns: rolling out the demonstration's option order (the tree's order: after option k comes
k + 1) as a teacher in the semi-MDP; cloning it into the MaskablePPO policy (cross-entropy on
the unmasked option distribution, with synthetic decisions that teach the clone that the
order depends on the last option alone, then the critic fitted to the teacher's discounted
returns, so that PPO's first updates start from sensible advantages); the DAgger rounds
(Ross et al. 2011: the clone so far acts, straying now and then, and every state it reaches
is labelled with the teacher's choice there); the selection that keeps the fine-tuned
policy only when it does at least as well as the cloned one on its own seeded episodes;
and :func:`fit_high_level`, which does all of it. Without the warm start the high level
starts from a uniform policy over 28 options and, on 256 decisions, learned almost nothing
(goal rate 0.04 over five training seeds; with it 0.64, the chain's rate:
``benchmarks/high_level_variants.py``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np


def demo_order(last: int | None, n_options: int) -> int:
    """The teacher's choice: the first option, then the next one in the tree's order (the
    last one again once the order is through: it ends at the goal)."""
    return 0 if last is None else min(last + 1, n_options - 1)


@dataclass
class TeacherData:
    """Decisions labelled by the teacher: high-level observations, the teacher's options
    there, masks, returns-to-go of the episode as it was acted."""

    observations: np.ndarray
    actions: np.ndarray
    masks: np.ndarray
    returns: np.ndarray
    goals: int
    episodes: int
    masked: int  # teacher decisions the masks forbade (taken, not cloned)
    base_size: int  # the env observation's length: the rest says which option ran last
    off_order: int = 0  # decisions where the actor (a DAgger round's clone) chose otherwise

    def joined(self, other: TeacherData) -> TeacherData:
        """Both sets of decisions (DAgger aggregates every round's)."""
        return TeacherData(
            observations=np.concatenate([self.observations, other.observations]),
            actions=np.concatenate([self.actions, other.actions]),
            masks=np.concatenate([self.masks, other.masks]),
            returns=np.concatenate([self.returns, other.returns]),
            goals=self.goals + other.goals,
            episodes=self.episodes + other.episodes,
            masked=self.masked + other.masked,
            base_size=self.base_size,
            off_order=self.off_order + other.off_order,
        )


#: Who chooses the option that runs in a rollout: (high-level observation, mask, the
#: teacher's choice there) -> option.
Actor = Callable[[np.ndarray, np.ndarray, int], int]


def teacher_rollouts(
    semi: Any, seeds: list[int], gamma: float, actor: Actor | None = None
) -> TeacherData:
    """Run the demo order in ``semi`` (a SemiMdpEnv) once per seed; its decisions.

    Every decision is kept, also those whose option the mask forbids (the chain takes
    them; ``masked`` counts them): the clone learns the order itself, and the masks act
    only when it decides. With ``actor`` (a DAgger round) the actor's options run, and each
    decision is labelled with the teacher's choice after the option the actor ran last;
    ``goals`` are then the actor's.
    """
    obs_rows, actions, masks, returns = [], [], [], []
    goals = masked = off_order = 0
    n = len(semi.library)
    for seed in seeds:
        obs, _ = semi.reset(seed=int(seed))
        last: int | None = None
        decisions: list[tuple[np.ndarray, int, np.ndarray]] = []
        rewards: list[float] = []
        done, info = False, {}
        while not done:
            mask = semi.action_masks()
            label = demo_order(last, n)
            k = label if actor is None else actor(obs, mask, label)
            off_order += int(k != label)
            decisions.append((obs, label, mask))
            obs, reward, terminated, truncated, info = semi.step(k)
            rewards.append(float(reward))
            last, done = k, terminated or truncated
        goals += int(bool(info.get("is_success")))
        to_go, running = [], 0.0
        for r in reversed(rewards):
            running = r + gamma * running
            to_go.append(running)
        for (o, k, mask), g in zip(decisions, reversed(to_go), strict=True):
            masked += int(not mask[k])
            obs_rows.append(o)
            actions.append(k)
            masks.append(mask)
            returns.append(g)
    return TeacherData(
        observations=np.asarray(obs_rows, dtype=np.float32),
        actions=np.asarray(actions, dtype=np.int64),
        masks=np.asarray(masks, dtype=bool),
        returns=np.asarray(returns, dtype=np.float32),
        goals=goals,
        episodes=len(seeds),
        masked=masked,
        base_size=int(semi.task_env.observation_space.shape[0]),
        off_order=off_order,
    )


#: Where a DAgger round's noise moves the demo order's choice k + 1 after option k: back to
#: k - 1 or k again (a step back, a retry), or on to k + 2 or k + 3 (one or two skipped).
NOISE_OFFSETS = (-2, -1, 1, 2)


def sampling_actor(model: Any, rng: np.random.Generator, noise: float = 0.0) -> Actor:
    """A DAgger round's actor: samples ``model``'s option distribution (within the mask)
    with its own generator, so that the round visits the states near the clone's choices
    and is the same on every machine whatever else drew from torch's generator. With
    probability ``noise`` it runs instead an option near the teacher's choice
    (:data:`NOISE_OFFSETS`): a well-cloned policy almost never strays by itself, and the
    states it must still answer, such as those two missed terminations in a row leave (the
    robot behind the order), are reached only by straying."""
    import torch

    policy = model.policy

    def choose(obs: np.ndarray, mask: np.ndarray, label: int) -> int:
        if noise and rng.random() < noise:
            near = [label + d for d in NOISE_OFFSETS if 0 <= label + d < len(mask)]
            near = [k for k in near if mask[k]]
            if near:
                return int(rng.choice(near))
        with torch.no_grad():
            batch = torch.as_tensor(np.asarray(obs, dtype=np.float32)[None], device=policy.device)
            probs = policy.get_distribution(batch).distribution.probs[0].cpu().numpy()
        allowed = np.where(mask, probs.astype(np.float64), 0.0)
        if allowed.sum() <= 0.0:
            allowed = mask.astype(np.float64)
        return int(rng.choice(len(allowed), p=allowed / allowed.sum()))

    return choose


def imitation_rounds(episodes: list[int], rounds: int) -> list[list[int]]:
    """The warm start's episodes split over its rounds, in order (the first ones the
    teacher's), as evenly as they go; every round gets at least one."""
    if not 1 <= rounds <= max(len(episodes), 1):
        raise ValueError(f"{rounds} imitation rounds for {len(episodes)} episodes")
    sizes = [len(episodes) // rounds + int(r < len(episodes) % rounds) for r in range(rounds)]
    starts = np.cumsum([0, *sizes])
    return [episodes[a:b] for a, b in zip(starts[:-1], starts[1:], strict=True)]


def clone_into(model: Any, data: TeacherData, config: Any, seed: int) -> float:
    """:func:`clone_teacher` with the high level's settings (``config.imitation_*``)."""
    return clone_teacher(
        model,
        data,
        epochs=config.imitation_epochs,
        batch_size=config.batch_size,
        learning_rate=config.imitation_learning_rate,
        seed=seed,
        synthetic=config.imitation_synthetic,
    )


def imitate(
    model: Any, semi: Any, rounds: list[list[int]], config: Any, seed: int
) -> tuple[TeacherData, list[str]]:
    """The warm start: the teacher's episodes (``rounds[0]``) cloned into ``model``, then per
    DAgger round the clone's own episodes, relabelled, added to everything so far and cloned
    again; the decisions cloned last and what each round did."""
    data = teacher_rollouts(semi, rounds[0], config.gamma)
    notes = [
        f"the demo order reached the goal in {data.goals}/{data.episodes} warm-start "
        f"episodes ({len(data.actions)} decisions cloned, {data.masked} masked)"
    ]
    clone_into(model, data, config, seed)
    for r, episodes in enumerate(rounds[1:], start=1):
        actor = sampling_actor(model, np.random.default_rng([seed, r]), config.imitation_noise)
        acted = teacher_rollouts(semi, episodes, config.gamma, actor)
        data = data.joined(acted)
        clone_into(model, data, config, seed + r)
        notes.append(
            f"DAgger round {r}: the clone reached the goal in {acted.goals}/{acted.episodes} "
            f"episodes and chose off the demo order in {acted.off_order} of "
            f"{len(acted.actions)} decisions (all relabelled; {len(data.actions)} cloned)"
        )
    return data, notes


def clone_teacher(
    model: Any,
    data: TeacherData,
    *,
    epochs: int,
    batch_size: int,
    learning_rate: float,
    seed: int,
    synthetic: float = 0.0,
) -> float:
    """Fit the policy's option distribution to the teacher (cross-entropy), then its critic
    to the teacher's returns; returns the final cross-entropy.

    The distribution is the unmasked one: where the masks allow only the teacher's option,
    the masked cross-entropy is zero whatever the policy, and the clone would learn nothing.
    ``synthetic`` is the share of each minibatch replaced by synthetic decisions: the env
    observation of a decision drawn at random with a last option (or none) and a missed flag
    drawn at random, labelled with the demo order's choice after that option. The order
    depends on the option that ran last alone; a clone of the teacher's episodes alone also
    reads the robot's position as the phase, and chooses an earlier option wherever an
    option overshot or stopped short, and it has never seen the states after the tree's last
    option missed its termination, where the deployed policy decides
    (``stepping-full`` seeds 0 and 3). The critic keeps the true states.
    """
    import torch

    from stages.train.sb3_utils import fit_value, is_critic, minibatch_fit

    policy = model.policy
    if len(data.actions) == 0:
        raise ValueError("the teacher made no decision: nothing to clone")
    obs = torch.as_tensor(data.observations, device=policy.device)
    actions = torch.as_tensor(data.actions, device=policy.device)
    params = [p for name, p in policy.named_parameters() if not is_critic(name)]

    draws = torch.Generator().manual_seed(seed + 2)
    base, n = data.base_size, int(model.action_space.n)
    missed_flag = data.observations.shape[1] == base + n + 2
    # the teacher's choice after each option, and at index n after none
    order_after = torch.tensor([demo_order(k, n) for k in range(n)] + [demo_order(None, n)])

    def batch_loss(idx: torch.Tensor) -> torch.Tensor:
        rows, labels = obs[idx], actions[idx]
        if synthetic:
            made = torch.rand(len(idx), generator=draws) < synthetic
            m = int(made.sum())
            if m:
                other = torch.randint(len(obs), (m,), generator=draws)
                last = torch.randint(n + 1, (m,), generator=draws)  # n: no option ran yet
                fake = obs[other].clone()
                fake[:, base : base + n + 1] = torch.nn.functional.one_hot(last, n + 1).float()
                if missed_flag:
                    flag = (torch.rand(m, generator=draws) < 0.5) & (last < n)
                    fake[:, base + n + 1] = flag.float()
                rows, labels = rows.clone(), labels.clone()
                rows[made] = fake.to(obs.device)
                labels[made] = order_after[last].to(labels.device)
        return -policy.get_distribution(rows).log_prob(labels).mean()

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
    fit_value(
        policy,
        data.observations,
        data.returns,
        epochs=max(epochs // 2, 1),
        batch_size=batch_size,
        learning_rate=learning_rate,
        seed=seed + 1,
    )
    return loss_value


def semi_mdp_score(semi: Any, model: Any, seeds: list[int]) -> tuple[float, float]:
    """(goal rate, mean return) of ``model``'s deterministic choices on seeded episodes."""
    goals, total = 0, 0.0
    for seed in seeds:
        obs, _ = semi.reset(seed=int(seed))
        done, episode_return, info = False, 0.0, {}
        while not done:
            action, _ = model.predict(obs, deterministic=True, action_masks=semi.action_masks())
            obs, reward, terminated, truncated, info = semi.step(int(action))
            episode_return += float(reward)
            done = terminated or truncated
        goals += int(bool(info.get("is_success")))
        total += episode_return
    return goals / max(len(seeds), 1), total / max(len(seeds), 1)


@dataclass
class HighLevelFit:
    """What :func:`fit_high_level` produced."""

    model: Any
    curve: list[dict[str, float]]
    env_steps: int  # teacher, PPO and selection episodes together: the training budget
    notes: list[str]
    kept: str | None = None  # "fine-tuned" or "cloned" when a selection ran
    # the cloned policy's weights before fine-tuning, while a selection is still to run
    cloned: dict[str, Any] | None = None


def selection_due(config: Any, fit: HighLevelFit) -> bool:
    """Whether the fine-tuned and the cloned policy are to be judged against each other:
    there is a clone, fine-tuning ran, and selection episodes are configured."""
    return fit.cloned is not None and bool(config.selection_episodes) and bool(config.decisions)


def kept_policy(tuned: tuple[float, float], cloned: tuple[float, float]) -> str:
    """The selection's rule on (goal rate, mean return): the fine-tuned policy stays when it
    does at least as well as the cloned one."""
    return "fine-tuned" if tuned >= cloned else "cloned"


def selection_note(
    kept: str, episodes: int, tuned: tuple[float, float], cloned: tuple[float, float]
) -> str:
    return (
        f"kept the {kept} policy (goal rate, return on {episodes} selection "
        f"episodes: fine-tuned {tuned[0]:.2f}, {tuned[1]:.1f}; cloned {cloned[0]:.2f}, "
        f"{cloned[1]:.1f})"
    )


def fit_high_level(
    config: Any,
    seeds: Any,
    make_semi: Callable[[int], Any],
    tensorboard_dir: str | None = None,
    select: bool = True,
) -> HighLevelFit:
    """The learned high level: the warm start on the demo order (``config.imitation_*``,
    its DAgger rounds included), MaskablePPO for ``config.decisions``, then the better of
    the two on selection episodes.

    ``config`` is a :class:`~stages.train.config.HighLevelConfig`, ``seeds`` the run's
    :class:`~stages.train.seeds.OptionsSeeds`, ``make_semi(env_seed)`` builds a SemiMdpEnv.
    With ``select=False`` the selection is left to the caller (the train stage judges the two
    policies on two workers at once): ``fit.cloned`` keeps the clone's weights when
    :func:`selection_due`, and ``model`` is the fine-tuned policy.
    """
    from stages.train.high_level import train_high_level

    semi = make_semi(seeds.high_level_env())
    training_seed = seeds.high_level_training()
    notes: list[str] = []
    warm_start = None
    if config.imitation_episodes:
        episodes = seeds.high_level_imitation(config.imitation_episodes)
        rounds = imitation_rounds(episodes, config.imitation_rounds)

        def warm_start(model: Any) -> None:
            notes.extend(imitate(model, semi, rounds, config, training_seed)[1])

    model, curve, cloned = train_high_level(
        semi, config, training_seed, tensorboard_dir, warm_start
    )
    fit = HighLevelFit(model, curve, semi.env_steps, notes, cloned=cloned)
    if not selection_due(config, fit):
        fit.cloned = None
        return fit
    if not select:
        return fit
    judge = make_semi(seeds.high_level_selection_env())
    chosen = seeds.high_level_selection(config.selection_episodes)
    tuned_weights = {k: v.clone() for k, v in model.policy.state_dict().items()}
    tuned = semi_mdp_score(judge, model, chosen)
    model.policy.load_state_dict(cloned)
    warm = semi_mdp_score(judge, model, chosen)
    fit.kept = kept_policy(tuned, warm)
    if fit.kept == "fine-tuned":
        model.policy.load_state_dict(tuned_weights)
    fit.env_steps += judge.env_steps
    fit.cloned = None
    notes.append(selection_note(fit.kept, len(chosen), tuned, warm))
    return fit
