"""The LLM side of the reward stage: the prompt, its glossary, and getting an expression back.

The prompt is the source report's §6.4.4 template (``prompts/reward.txt``) plus what the
report's future work asked for: a glossary of the observable features (name, unit, meaning)
and the annotations of the node, its parent and its siblings.

Small models answer in many shapes: a bare expression, ``reward = ...``, or a fenced
```` ```python ```` block holding a ``def`` whose ``return`` is the expression (SmolLM2
does that). :func:`extract_expressions` *parses* (never runs) such code with :mod:`ast`,
inlines the function's simple local assignments into the returned expression, rewrites
``obs["base_x"]``/``obs.base_x``/``np.abs`` spellings into the language's names, and
returns expression texts; :func:`stages.reward.expression.compile_expression` is still
the only gate to evaluation.
"""

from __future__ import annotations

import ast
import hashlib
import re
from collections.abc import Sequence
from pathlib import Path

from env.joints import PRISMATIC_JOINTS
from stages.reward.expression import FUNCTIONS, REDUCERS, ExpressionError, compile_expression
from stages.reward.tasks import LeafTask

REPO_ROOT = Path(__file__).resolve().parents[2]

ROBOT_SUMMARY = (
    "ARTER, a 13 t wheel-legged walking excavator: a chassis on four legs, each ending in a "
    "wheel (two front legs with swivel, stabilizer and steering joints; two rear legs that "
    "also have an extender), and a cabin carrying an arm (boom, dipper, telescope, shovel). "
    "It must cross a box obstacle on a long slab by lifting its wheels over it, pushing on "
    "the ground with the shovel, and then drive on to a goal."
)

_FIXED_GLOSSARY: dict[str, str] = {
    "base_x": "m, chassis position forward along the slab",
    "base_y": "m, chassis position sideways",
    "base_z": "m, chassis height",
    "base_vx": "m/s, forward speed of the chassis",
    "base_vy": "m/s, sideways speed",
    "base_vz": "m/s, vertical speed",
    "base_roll": "rad, roll (tilt sideways)",
    "base_pitch": "rad, pitch (nose up > 0)",
    "base_wx": "rad/s, roll rate",
    "base_wy": "rad/s, pitch rate",
    "base_wz": "rad/s, yaw rate",
    "shovel_dx": "m, shovel tip ahead of the chassis",
    "shovel_h": "m, shovel tip height above the surface below it",
    "obstacle_dx_front": "m, obstacle's near face ahead of the front axle (< 0 once past)",
    "obstacle_dx_rear": "m, obstacle's near face ahead of the rear axle",
    "goal_dx": "m, goal ahead of the chassis",
}


def glossary(names: Sequence[str], groups: dict[str, list[str]]) -> str:
    """One line per fixed feature, then the joint families and groups, compactly.

    Listing all ~70 features one per line would triple the prompt for small models; joint
    angles and speeds are named by pattern with the joint list instead.
    """
    lines = [f"- {n}: {_FIXED_GLOSSARY[n]}" for n in names if n in _FIXED_GLOSSARY]
    q_joints = [n[2:] for n in names if n.startswith("q_")]
    dq_joints = [n[3:] for n in names if n.startswith("dq_")]
    if q_joints:
        prismatic = [j for j in q_joints if j in PRISMATIC_JOINTS]
        lines.append(
            f"- q_<joint>: rad (m for {', '.join(prismatic) or 'none'}), joint "
            f"position, for joint in: {', '.join(q_joints)}"
        )
    if dq_joints:
        lines.append(
            f"- dq_<joint>: rad/s (m/s if prismatic), joint speed, for joint in: "
            f"{', '.join(dq_joints)}"
        )
    clearances = [n for n in names if n.endswith("_clearance")]
    if clearances:
        lines.append(
            f"- <wheel>_clearance: m, height of a wheel above the surface below it: "
            f"{', '.join(clearances)}"
        )
    usable = [g for g, members in groups.items() if any(m in names for m in members)]
    if usable:
        lines.append(f"- groups (use as sum(g), mean(g), min(g), max(g)): {', '.join(usable)}")
    return "\n".join(lines)


def load_template(path: str | Path) -> str:
    candidate = Path(path)
    if not candidate.is_absolute():
        candidate = REPO_ROOT / candidate
    if not candidate.is_file():
        from stages.base import StageError

        raise StageError(f"reward prompt template {path} does not exist")
    return candidate.read_text()


def template_hash(template: str) -> str:
    """sha256 of a template or rendered prompt, 16 hex digits (``source.prompt_hash``)."""
    return hashlib.sha256(template.encode()).hexdigest()[:16]


def describe_task(leaf: LeafTask, control_dt: float) -> str:
    """The node's annotation, or what we know without one (label, time span)."""
    if leaf.annotation:
        return leaf.annotation.rstrip(". ")
    span = (
        f"the part of the demonstration from {leaf.start * control_dt:.1f} s to "
        f"{leaf.end * control_dt:.1f} s"
    )
    return f"{leaf.label} ({span})" if leaf.label else span


def context_lines(leaf: LeafTask) -> str:
    lines = []
    if leaf.parent_annotation:
        lines.append(f"This task is part of a larger one: {leaf.parent_annotation.rstrip('. ')}.")
    for node_id, text in leaf.sibling_annotations[:4]:
        lines.append(f"Sibling task {node_id}: {text.rstrip('. ')}.")
    return "\n".join(lines)


def observed_changes(
    frames, names: Sequence[str], start: int, end: int, commands=None, top: int = 3
) -> str:
    """One line on the features that changed most over the segment (the report's
    R = L_R(annotation, O): the log, not only the annotation, informs the reward)."""
    from stages.reward.derive import rank_changes, segment_frames

    ranked = rank_changes(frames, names, start, end, commands)[:top]
    if not ranked:
        return "In the demonstration, no position or angle changed much during this task."
    seg = segment_frames(frames, start, end)
    index = {n: i for i, n in enumerate(names)}
    parts = [
        f"{n} went from {seg[0, index[n]]:.3g} to {seg[-1, index[n]]:.3g}" for n, _, _ in ranked
    ]
    return "In the demonstration of this task, " + "; ".join(parts) + "."


def feature_statistics(
    frames, names: Sequence[str], start: int, end: int, commands=None, top: int = 8
) -> str:
    """Start, end, min and max over the segment of the ``top`` features that changed most
    (relative to their range over the demo), one line each: statistics of the log, not the
    demo backend's derived reward, targets or termination."""
    from stages.reward.derive import rank_changes, segment_frames

    ranked = rank_changes(frames, names, start, end, commands)[:top]
    if not ranked:
        return "- no position or angle changed much during this part"
    seg = segment_frames(frames, start, end)
    index = {n: i for i, n in enumerate(names)}
    lines = []
    for name, _, _ in ranked:
        column = seg[:, index[name]]
        went = "increased" if column[-1] > column[0] else "decreased"
        lines.append(
            f"- {name} {went} from {column[0]:.3g} to {column[-1]:.3g} "
            f"(min {column.min():.3g}, max {column.max():.3g})"
        )
    return "\n".join(lines)


def build_prompt(
    template: str,
    leaf: LeafTask,
    robot_description: str,
    glossary_text: str,
    control_dt: float,
    extra: dict[str, str] | None = None,
) -> str:
    """The template with the node's texts filled in; ``extra`` adds placeholders
    (``statistics``, ``feedback``, ``max_terms``) a template may or may not use."""
    values = {
        "robot_description": robot_description,
        "glossary": glossary_text,
        "annotation": describe_task(leaf, control_dt),
        "context": context_lines(leaf),
        "observed": leaf.observed or "",
        "statistics": "",
        "feedback": "",
        **(extra or {}),
    }
    try:
        text = template.format(**values)
        while "\n\n\n" in text:
            text = text.replace("\n\n\n", "\n\n")
        return text
    except (KeyError, IndexError, ValueError) as error:
        from stages.base import StageError

        raise StageError(
            f"reward prompt template: bad placeholder {error} (allowed: "
            f"{', '.join('{' + k + '}' for k in values)})"
        ) from None


# -- extraction -------------------------------------------------------------------------------

_FENCE = re.compile(r"```[a-zA-Z]*\n?(.*?)(?:```|$)", re.DOTALL)
# "reward = ...", "1. Reward = ...", "- R = ...", "return ...", "The reward is ..."
_ASSIGNED = re.compile(
    r"^\s*(?:[-*]|\d+[.)])?\s*(?:(?:the\s+)?(?:reward|r)\s*(?:=|is\b)|return\s)\s*(.+)$",
    re.MULTILINE | re.IGNORECASE,
)
_INLINE = re.compile(r"`([^`\n]+)`")
_NAMESPACES = {"np", "numpy", "math", "torch"}
_FUNCTION_ALIASES = {"fabs": "abs", "absolute": "abs", "minimum": "min", "maximum": "max"}


class _Simplify(ast.NodeTransformer):
    """Rewrites common spellings into the language: obs['x'] / obs.x -> x, np.abs -> abs."""

    def __init__(self, names: set[str], locals_: dict[str, ast.expr]) -> None:
        self.names = names
        self.locals = locals_
        self.depth = 0

    def visit_Name(self, node: ast.Name) -> ast.AST:
        if node.id in self.locals and self.depth < 8:
            self.depth += 1
            replacement = self.visit(_copy(self.locals[node.id]))
            self.depth -= 1
            return replacement
        return node

    def visit_Subscript(self, node: ast.Subscript) -> ast.AST:
        key = node.slice
        if isinstance(key, ast.Constant) and isinstance(key.value, str) and key.value in self.names:
            return ast.copy_location(ast.Name(id=key.value, ctx=ast.Load()), node)
        return self.generic_visit(node)

    def visit_Attribute(self, node: ast.Attribute) -> ast.AST:
        if node.attr in self.names:
            return ast.copy_location(ast.Name(id=node.attr, ctx=ast.Load()), node)
        if isinstance(node.value, ast.Name) and node.value.id in _NAMESPACES:
            name = _FUNCTION_ALIASES.get(node.attr, node.attr)
            if name in FUNCTIONS or name in REDUCERS or name == "pi":
                return ast.copy_location(ast.Name(id=name, ctx=ast.Load()), node)
        return self.generic_visit(node)


def _copy(node: ast.expr) -> ast.expr:
    return ast.parse(ast.unparse(node), mode="eval").body


def _from_code(code: str, names: set[str]) -> list[str]:
    """Expressions in a code snippet: returns of functions, reward assignments, bare lines."""
    module = _parse_prefix(code)
    if module is None:
        return []
    found: list[str] = []
    for stmt in module.body:
        if isinstance(stmt, ast.FunctionDef):
            found.extend(_returns_of(stmt, names))
        elif (
            isinstance(stmt, ast.Assign)
            and len(stmt.targets) == 1
            or isinstance(stmt, ast.Expr)
            and not isinstance(stmt.value, ast.Constant)
            or isinstance(stmt, ast.Return)
            and stmt.value is not None
        ):
            found.append(_render(stmt.value, names, {}))
    return [f for f in found if f]


def _parse_prefix(code: str, max_cut: int = 12) -> ast.Module | None:
    """The longest parseable prefix of ``code`` (answers are often cut off mid-function)."""
    lines = code.rstrip().splitlines()
    for cut in range(min(max_cut, len(lines))):
        try:
            return ast.parse("\n".join(lines[: len(lines) - cut]))
        except (SyntaxError, ValueError, RecursionError, MemoryError):
            continue
    return None


def _returns_of(function: ast.FunctionDef, names: set[str]) -> list[str]:
    locals_: dict[str, ast.expr] = {}
    found = []
    for stmt in function.body:
        if (
            isinstance(stmt, ast.Assign)
            and len(stmt.targets) == 1
            and isinstance(stmt.targets[0], ast.Name)
        ):
            locals_[stmt.targets[0].id] = stmt.value
        elif (
            isinstance(stmt, ast.AugAssign)
            and isinstance(stmt.target, ast.Name)
            and stmt.target.id in locals_
        ):
            locals_[stmt.target.id] = ast.BinOp(
                left=locals_[stmt.target.id], op=stmt.op, right=stmt.value
            )
        elif isinstance(stmt, ast.Return) and stmt.value is not None:
            found.append(_render(stmt.value, names, dict(locals_)))
    return found


def _render(node: ast.expr, names: set[str], locals_: dict[str, ast.expr]) -> str:
    try:
        simplified = _Simplify(names, locals_).visit(_copy(node))
        return ast.unparse(simplified)
    except (RecursionError, ValueError, TypeError):
        return ""


def extract_expressions(answer: str, names: Sequence[str]) -> list[str]:
    """Candidate expression texts found in an LLM answer, most explicit first, deduplicated."""
    known = set(names) | {f"prev_{n}" for n in names}
    found: list[str] = []
    first_line = answer.strip().splitlines()[0] if answer.strip() else ""
    # The prompt ends with "reward =": the answer's first line often *is* the expression.
    if first_line and not first_line.startswith("```"):
        found.extend(_from_code(first_line.strip().rstrip(";"), known))
    for block in _FENCE.findall(answer):
        found.extend(_from_code(block, known))
    for match in _ASSIGNED.findall(answer):
        found.extend(_from_code(match.strip().rstrip(".;"), known))
    for match in _INLINE.findall(answer):
        found.extend(_from_code(match, known))
    unique: list[str] = []
    for text in found:
        if text not in unique:
            unique.append(text)
    return unique


def pick_expression(
    answer: str, names: Sequence[str], groups: dict[str, list[str]]
) -> tuple[str | None, str | None]:
    """(expression, error): the first extracted text that compiles, else the first one found
    (so its compile error is recorded), else (None, why nothing was found)."""
    candidates = extract_expressions(answer, names)
    if not candidates:
        return None, "no expression found in the answer"
    for text in candidates:
        try:
            compile_expression(text, names, groups)
            return text, None
        except ExpressionError:
            continue
    return candidates[0], None
