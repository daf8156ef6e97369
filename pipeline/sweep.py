"""``arter sweep``: one base manifest, many children (seeds x settings), shared upstream work.

Owns planning a sweep: parsing ``--seeds`` and ``--set key=v1,v2`` (checked against the
base manifest before anything runs: an unknown key or a value of the wrong type is a
one-line error naming it), the children (complete manifests a person can open and rerun,
named after their settings), which leading stages all children share (those before the
first stage whose settings differ: computed once, in the sweep's ``shared/`` folder), and
the sweep's own record ``sweep.json``. Running it is :mod:`pipeline.sweep_run`.

A sweep folder::

    DIR/sweep.json                 what was asked, the children, the shared stages
    DIR/tree/                      the code the sweep runs (a copy taken when it started)
    DIR/shared/<group>.json        a shared group's stages (their files in shared/<group>/)
    DIR/children/<name>.json       one manifest per child (run_dir ../runs/<name>,
                                   shared_dirs ../shared, its group's results copied in)
    DIR/runs/<name>/               each child's own stages' files
"""

from __future__ import annotations

import hashlib
import itertools
import json
import re
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from pipeline.errors import ManifestError, validation_problems
from pipeline.manifest import manifest_model
from pipeline.store import LoadedManifest, load_manifest
from pipeline.working_copy import RESULT_KEYS, retarget_paths
from stages import STAGE_ORDER
from stages.base import StageError

SWEEP_FILE = "sweep.json"
#: What a seed may vary: one stage's own seed, or the manifest's (every stage reruns).
SEED_TARGETS = (*STAGE_ORDER, "manifest")


class SetOption(BaseModel):
    """One ``--set key=v1,v2``."""

    model_config = ConfigDict(extra="forbid")

    key: str
    values: list[Any]


class SweepChild(BaseModel):
    """One child manifest of a sweep."""

    model_config = ConfigDict(extra="forbid")

    name: str
    seed: int | None = Field(description="The seed this child gives --seed-stage.")
    shared: str | None = Field(None, description="The shared group it takes stages from.")
    settings: dict[str, Any] = Field(description="key -> value of the --set options.")
    manifest: str = Field(description="Relative to the sweep folder.")

    @property
    def configuration(self) -> str:
        """What the child is apart from its seed: the label comparisons group by."""
        return ", ".join(f"{k}={json.dumps(v)}" for k, v in self.settings.items()) or "base"


_OWN_BOX: float | None = None


class EvaluationRequest(BaseModel):
    """Re-evaluate every finished child: N episodes from seed K, at these box heights."""

    model_config = ConfigDict(extra="forbid")

    episodes: int = Field(ge=1)
    seed_offset: int = Field(ge=0)
    obstacle_heights: list[float | None] = Field(
        default_factory=lambda: [_OWN_BOX], description="None: the manifest's own box."
    )


class SweepSpec(BaseModel):
    """``sweep.json``: everything needed to run or resume the sweep."""

    model_config = ConfigDict(extra="forbid")

    base: str = Field(description="The base manifest, as given.")
    base_config: dict[str, Any] = Field(description="Its config half when the sweep started.")
    seeds: list[int]
    seed_stage: str
    sets: list[SetOption]
    groups: dict[str, list[str]] = Field(
        description="Shared groups: name -> the leading stages computed once (shared/<name>.json)."
    )
    children: list[SweepChild]
    evaluation: EvaluationRequest | None = Field(None, description="Run after each child.")
    code: dict[str, Any] = Field(default_factory=dict, description="Where the code came from.")


def parse_seeds(text: str) -> list[int]:
    """``"0-4"``, ``"0,2,7"`` or a mix: the seeds, in order, without repeats."""
    seeds: list[int] = []
    for part in filter(None, (p.strip() for p in text.split(","))):
        match = re.fullmatch(r"(\d+)(?:-(\d+))?", part)
        if not match:
            raise StageError(f"--seeds {text!r}: {part!r} is not a seed or a range like 0-4")
        low, high = int(match[1]), int(match[2] or match[1])
        if high < low:
            raise StageError(f"--seeds {text!r}: range {part!r} runs backwards")
        seeds += [s for s in range(low, high + 1) if s not in seeds]
    if not seeds:
        raise StageError("--seeds: give at least one seed")
    return seeds


def _split_values(text: str) -> list[str]:
    """Split at commas outside brackets and quotes: ``[1, 2],3`` -> ``["[1, 2]", "3"]``."""
    parts, depth, quote, current = [], 0, False, ""
    for char in text:
        if char == '"':
            quote = not quote
        elif not quote and char in "[{":
            depth += 1
        elif not quote and char in "]}":
            depth -= 1
        if char == "," and depth == 0 and not quote:
            parts.append(current)
            current = ""
        else:
            current += char
    return [*parts, current]


def _value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text  # a bare word: a string


def parse_set(text: str) -> SetOption:
    """``stages.train.ppo_steps=512,1024`` -> key and values (JSON, else strings)."""
    key, sep, values = text.partition("=")
    if not sep or not key.strip() or not values.strip():
        raise StageError(f"--set {text!r}: expected KEY=VALUE[,VALUE...]")
    if key.split(".")[0] in RESULT_KEYS:
        raise StageError(f"--set {text!r}: results are written by runs, not set")
    return SetOption(key=key.strip(), values=[_value(v.strip()) for v in _split_values(values)])


def _check_key(defaults: dict[str, Any], key: str) -> None:
    """The key must name a setting of the base manifest (its defaults included)."""
    current: Any = defaults
    parts = key.split(".")
    for i, part in enumerate(parts):
        if not isinstance(current, dict) or part not in current:
            where = ".".join(parts[:i]) or "the manifest"
            raise StageError(f"--set {key}: unknown key {part!r} in {where}")
        current = current[part]


def _apply(config: dict[str, Any], key: str, value: Any) -> None:
    parts = key.split(".")
    node = config
    for part in parts[:-1]:
        node = node.setdefault(part, {})
    node[parts[-1]] = value


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_.-")[:60] or "x"


def child_name(base: str, settings: dict[str, Any], seed: int | None) -> str:
    """``stepping-ppo_steps-512-seed3``: the base name, each setting's last key part and value."""
    short = [k.split(".")[-1] for k in settings]
    keys = short if len(set(short)) == len(short) else list(settings)
    parts = [base]
    for key, value in zip(keys, settings.values(), strict=True):
        parts.append(f"{_slug(key)}-{_slug(json.dumps(value).strip(chr(34)))}")
    if seed is not None:
        parts.append(f"seed{seed}")
    return "-".join(parts)[:100]


def _config_of(loaded: LoadedManifest) -> dict[str, Any]:
    return {k: v for k, v in json.loads(json.dumps(loaded.raw)).items() if k not in RESULT_KEYS}


def _child_config(
    base: dict[str, Any], settings: dict[str, Any], seed: int | None, seed_stage: str, name: str
) -> dict[str, Any]:
    config = json.loads(json.dumps(base))
    for key, value in settings.items():
        _apply(config, key, value)
    if seed is not None:
        if seed_stage == "manifest":
            config["seed"] = seed
        else:
            _apply(config, f"stages.{seed_stage}.seed", seed)
    config["name"] = name
    config.pop("$schema", None)
    config["run_dir"] = f"../runs/{name}"
    config["shared_dirs"] = ["../shared"]
    return config


def _validate_child(config: dict[str, Any], settings: dict[str, Any], name: str) -> None:
    try:
        manifest_model().model_validate(config)
    except ValidationError as exc:
        where, message = validation_problems(exc, config)[0]
        told = ", ".join(f"{k}={json.dumps(v)}" for k, v in settings.items()) or "the base"
        raise StageError(f"--set {told} (child {name}): {where}: {message}") from None


def _prefix_key(config: dict[str, Any], upto: int) -> str:
    """What decides the results of the first ``upto + 1`` stages of a child."""
    stages = config.get("stages") or {}
    return json.dumps(
        {
            "env": config.get("env"),
            "seed": config.get("seed"),
            "protocol": config.get("protocol"),
            "stages": {s: stages.get(s) for s in STAGE_ORDER[: upto + 1]},
        },
        sort_keys=True,
    )


def _groups(
    configs: list[dict[str, Any]], names: list[str]
) -> dict[str, tuple[list[str], list[str]]]:
    """Shared groups: name -> (stages, children). A child shares its leading stages with
    every other child whose settings of those stages (and env, seed, protocol) are the
    same; its last configured stage, the one the sweep measures, is never shared."""
    groups: dict[str, tuple[list[str], list[str]]] = {}
    for config, name in zip(configs, names, strict=True):
        configured = [s for s in STAGE_ORDER if (config.get("stages") or {}).get(s) is not None]
        depth = -1
        for k in range(len(STAGE_ORDER)):
            if STAGE_ORDER[k] not in configured[:-1]:
                break
            key = _prefix_key(config, k)
            if sum(_prefix_key(other, k) == key for other in configs) < 2:
                break
            depth = k
        if depth < 0:
            continue
        stages = list(STAGE_ORDER[: depth + 1])
        digest = hashlib.sha256(_prefix_key(config, depth).encode()).hexdigest()[:8]
        group = f"{stages[-1]}-{digest}"
        groups.setdefault(group, (stages, []))[1].append(name)
    return groups


def plan_sweep(
    base_path: Path,
    out: Path,
    seeds: list[int],
    seed_stage: str,
    sets: list[SetOption],
    evaluation: EvaluationRequest | None = None,
) -> SweepSpec:
    """Every child of the sweep, checked; nothing is written or run."""
    if seed_stage not in SEED_TARGETS:
        raise StageError(f"--seed-stage {seed_stage!r}: one of {', '.join(SEED_TARGETS)}")
    loaded = load_manifest(base_path)
    base = _config_of(loaded)
    if isinstance(base.get("stages"), dict):  # settings naming files beside the base manifest
        base["stages"] = retarget_paths(base["stages"], loaded.manifest_dir, out / "children")
    defaults = loaded.manifest.model_dump(mode="json", by_alias=True, exclude=set(RESULT_KEYS))
    for option in sets:
        _check_key(defaults, option.key)
    if seed_stage != "manifest" and loaded.manifest.stage_config(seed_stage) is None:
        raise StageError(f"--seed-stage {seed_stage}: the base manifest does not configure it")
    combos = list(itertools.product(*(o.values for o in sets))) or [()]
    children, configs = [], []
    for combo, seed in itertools.product(combos, seeds):
        settings = {o.key: v for o, v in zip(sets, combo, strict=True)}
        name = child_name(loaded.manifest.name, settings, seed)
        config = _child_config(base, settings, seed, seed_stage, name)
        _validate_child(config, settings, name)
        manifest = f"children/{name}.json"
        children.append(SweepChild(name=name, seed=seed, settings=settings, manifest=manifest))
        configs.append(config)
    names = [c.name for c in children]
    if len(set(names)) < len(names):
        raise StageError("two children would get the same name; shorten the --set values")
    groups = _groups(configs, names)
    for group, (_, members) in groups.items():
        for child in children:
            if child.name in members:
                child.shared = group
    return SweepSpec(
        base=str(base_path),
        base_config=base,
        seeds=seeds,
        seed_stage=seed_stage,
        sets=sets,
        groups={name: stages for name, (stages, _) in groups.items()},
        children=children,
        evaluation=evaluation,
    )


def child_config(spec: SweepSpec, child: SweepChild) -> dict[str, Any]:
    """The config half of ``child``'s manifest."""
    return _child_config(spec.base_config, child.settings, child.seed, spec.seed_stage, child.name)


def shared_config(spec: SweepSpec, group: str) -> dict[str, Any]:
    """The manifest of one shared group (``shared/<group>.json``, files in ``shared/<group>/``):
    a member's config with only the group's stages, on the base manifest's runner (a sweep
    that varies ``runner`` shares the stages before the one it measures, and these must not
    run on whichever runner the first member happens to have)."""
    member = next(c for c in spec.children if c.shared == group)
    config = child_config(spec, member)
    if "runner" in spec.base_config:
        config["runner"] = spec.base_config["runner"]
    stages = config.get("stages") or {}
    config["stages"] = {s: v for s, v in stages.items() if s in spec.groups[group]}
    config["name"] = f"{spec.base_config['name']}-{group}"[:100]
    config["run_dir"] = group
    config["shared_dirs"] = []
    # shared/<group>.json lies as deep as children/<name>.json: the settings naming files,
    # aimed from children/, reach them from shared/ too
    return config


def load_spec(out: Path) -> SweepSpec | None:
    path = out / SWEEP_FILE
    if not path.is_file():
        return None
    try:
        return SweepSpec.model_validate_json(path.read_text())
    except ValidationError as exc:
        problems = validation_problems(exc, json.loads(path.read_text()))
        raise ManifestError(str(path), problems) from None
