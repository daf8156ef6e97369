"""The annotation prompt: the report's §6.4.3 template with the robot description and log.

``prompts/annotate.txt`` holds the report's words with two placeholders:
``{robot_description}`` (the generated minimal URDF) and ``{log_summary}`` (the kinematic
sentences of the segment, or nothing). They are replaced literally, not with str.format,
so braces elsewhere in a template or a description are harmless.
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

from stages.base import StageError

ROBOT_PLACEHOLDER = "{robot_description}"
LOG_PLACEHOLDER = "{log_summary}"

#: Words that name a part group in free text (the VLM's answer), per env.joints part.
PART_WORDS: dict[str, str] = {
    "wheels": r"\bwheels?\b",
    "steering": r"\bsteer(?:s|ing|ed)?\b",
    "cabin": r"\b(?:cabin|turntable|superstructure)\b",
    "boom": r"\bboom\b",
    "dipper": r"\b(?:dipper|stick)\b",
    "telescope": r"\btelescop(?:e|ic|es|ing)\b",
    "shovel": r"\b(?:shovel|bucket)\b",
    "wrist": r"\b(?:wrist|tilt|rotator|roto)\b",
    "legs": r"\b(?:legs?|stabili[sz]ers?|swivel|extenders?)\b",
}


def read_text(path: Path, what: str) -> str:
    if not path.is_file():
        raise StageError(f"{what} not found: {path}")
    return path.read_text(encoding="utf-8")


def load_template(path: Path) -> str:
    template = read_text(path, "annotation prompt template")
    if ROBOT_PLACEHOLDER not in template:
        raise StageError(f"prompt template {path} lacks the {ROBOT_PLACEHOLDER} placeholder")
    return template


def build_prompt(template: str, robot_description: str, log_summary: str | None) -> str:
    text = template.replace(ROBOT_PLACEHOLDER, robot_description.strip())
    summary = f"The robot's log for this segment says: {log_summary}" if log_summary else ""
    return text.replace(LOG_PLACEHOLDER, summary).strip()


def prompt_hash(prompt: str) -> str:
    return hashlib.sha256(prompt.encode("utf-8")).hexdigest()[:16]


def parts_named(text: str) -> list[str]:
    """Part groups a free-text description mentions, in env.joints order."""
    lowered = text.lower()
    return [part for part, pattern in PART_WORDS.items() if re.search(pattern, lowered)]
