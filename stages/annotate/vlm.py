"""The ``transformers`` annotate backend: a local vision-language model describes each node.

As in the source report (§6.4.3, VideoLLaMA3 on MoviePy clips), each node's clip is shown
to the model with the report's prompt and the robot's minimal URDF; as its formalization
allows (video and log together), the kinematic sentences of the node can be added. The
model is any image-text-to-text checkpoint in a local folder (SmolVLM2, Idefics3, Qwen2.5-VL,
...), loaded offline with ``AutoProcessor`` and ``AutoModelForImageTextToText``; frames go
in as a list of images, which every such model accepts.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from stages.annotate.clips import DemoVideo
from stages.annotate.config import TransformersAnnotateConfig
from stages.annotate.inputs import DemoJob, load_log
from stages.annotate.kinematic import kinematic_annotation
from stages.annotate.prompting import (
    build_prompt,
    load_template,
    parts_named,
    prompt_hash,
    read_text,
)
from stages.annotate.robot_description import read_joint_limits
from stages.annotate.stage import (
    DemoAnnotations,
    add_clips,
    described_nodes,
    resolve_resource,
    run_stage,
)
from stages.base import StageContext, StageError, StageOutput
from stages.types import Annotation, GenerationSettings, ModelAnswer

#: Loaded models by (path, device, dtype): a worker process loads each model once.
_MODELS: dict[tuple[str, str, str], tuple[Any, Any]] = {}


def load_model(path: Path, device: str, dtype: str) -> tuple[Any, Any]:
    """(processor, model) from a local folder; a one-line StageError when it cannot be."""
    key = (str(path), device, dtype)
    if key in _MODELS:
        return _MODELS[key]
    if not path.is_dir():
        raise StageError(
            f"vision-language model not found: {path} (model_path must be a local "
            "folder saved with save_pretrained)"
        )
    import torch
    from transformers import AutoModelForImageTextToText, AutoProcessor

    try:
        processor = AutoProcessor.from_pretrained(path, local_files_only=True)
        model = AutoModelForImageTextToText.from_pretrained(
            path, local_files_only=True, dtype=getattr(torch, dtype)
        )
    except (OSError, ValueError, KeyError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise StageError(f"cannot load vision-language model from {path}: {first}") from None
    if getattr(processor, "chat_template", None) is None:
        raise StageError(f"vision-language model at {path} has no chat template")
    try:
        model = model.to(device).eval()
    except (RuntimeError, AssertionError) as exc:
        raise StageError(
            f"cannot move the model to device {device!r}: {str(exc).splitlines()[0]}"
        ) from None
    _MODELS[key] = (processor, model)
    return processor, model


def generate_text(
    processor: Any,
    model: Any,
    frames: list,
    prompt: str,
    config: TransformersAnnotateConfig,
    seed: int,
) -> str:
    """The model's answer to the prompt about the frames (new tokens only, decoded)."""
    import torch

    messages = [
        {
            "role": "user",
            "content": [*({"type": "image"} for _ in frames), {"type": "text", "text": prompt}],
        }
    ]
    text = processor.apply_chat_template(messages, add_generation_prompt=True, tokenize=False)
    inputs = processor(text=[text], images=[frames], return_tensors="pt")
    inputs = {
        k: (v.to(model.device, dtype=model.dtype) if v.is_floating_point() else v.to(model.device))
        for k, v in inputs.items()
    }
    settings: dict[str, Any] = {
        "max_new_tokens": config.max_new_tokens,
        "do_sample": config.do_sample,
    }
    if config.do_sample:
        settings["temperature"] = config.temperature
        torch.manual_seed(seed)
    with torch.inference_mode():
        output = model.generate(**inputs, **settings)
    new_tokens = output[:, inputs["input_ids"].shape[1] :]
    return processor.batch_decode(new_tokens, skip_special_tokens=True)[0]


def annotate_demo(job: DemoJob) -> DemoAnnotations:
    """All nodes of one demo with the model (top-level so the task runner can pickle it)."""
    started = time.perf_counter()
    config = TransformersAnnotateConfig.model_validate(job.config)
    if job.video is None:
        raise StageError(f"{job.demo_id} has no video: the transformers backend needs one")
    model_path = resolve_resource(config.model_path, job.manifest_dir)
    processor, model = load_model(model_path, config.device, config.dtype)
    template = load_template(resolve_resource(config.prompt, job.manifest_dir))
    description_path = resolve_resource(config.robot_description, job.manifest_dir)
    description = read_text(description_path, "robot description")
    limits = read_joint_limits(description_path)
    log = load_log(job.csv) if config.include_kinematic else None
    tree = job.tree
    model_id = getattr(model.config, "_name_or_path", "") or model_path.name
    annotations: dict[str, Annotation] = {}
    clip_seconds = 0.0
    setup_seconds = time.perf_counter() - started
    with DemoVideo(Path(job.video), job.sim_seconds) as video:
        for node in described_nodes(tree):
            node_started = time.perf_counter()
            window = video.window(node.t_start, node.t_end)
            frames = video.sample(window, config.frame_fps, config.num_frames, config.frame_width)
            summary = None
            if log is not None:
                summary = kinematic_annotation(
                    log, node, limits, config.thresholds, job.obstacle_depth
                ).text
            prompt = build_prompt(template, description, summary)
            raw = generate_text(processor, model, frames, prompt, config, job.seed)
            text = " ".join(raw.split())
            answer = ModelAnswer(
                model=model_id,
                model_type=model.config.model_type,
                prompt_sha256=prompt_hash(prompt),
                prompt_chars=len(prompt),
                frames=len(frames),
                generation=GenerationSettings(
                    max_new_tokens=config.max_new_tokens,
                    do_sample=config.do_sample,
                    temperature=config.temperature if config.do_sample else None,
                ),
                log_summary=summary,
                raw=raw,
                seconds=round(time.perf_counter() - node_started, 4),
            )
            annotations[node.id] = Annotation(
                backend=TransformersBackend.name,
                version=TransformersBackend.version,
                text=text,
                parts=parts_named(text),
                model_answer=answer,
            )
        clip_seconds = add_clips(job, video, annotations, config.clips.model_dump())
    return DemoAnnotations(
        demo_id=job.demo_id,
        annotations=annotations,
        seconds=time.perf_counter() - started,
        setup_seconds=setup_seconds,
        clip_seconds=clip_seconds,
    )


class TransformersBackend:
    """Describe each segment node's clip with a local vision-language model."""

    name = "transformers"
    version = "1"

    def __init__(self, config: TransformersAnnotateConfig) -> None:
        self.config = config

    def run(self, ctx: StageContext) -> StageOutput:
        return run_stage(ctx, self.config, annotate_demo, "annotate/transformers")
