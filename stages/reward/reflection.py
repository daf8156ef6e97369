"""Reward reflection: what one round's validation results tell the model in the next round.

Eureka feeds training statistics of each reward component back into the next prompt; here
the statistics are the ones validation already computes against the demonstration: which
checks a candidate failed, in words, and each additive term's return on the demonstrated
segment, when holding still and under random actions (a term that earns as much without
doing the task does not tell the task apart). Owns :func:`feedback_text`; the backend puts
it into the ``{feedback}`` placeholder of the prompt.
"""

from __future__ import annotations

from collections.abc import Sequence

from stages.types import RewardCandidate, TermReturns


def _number(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.3g}"


def outcome(candidate: RewardCandidate) -> str:
    """Why a candidate failed (or that it passed), in one line."""
    if candidate.cut:
        return "the answer was cut at the token limit before it ended"
    if candidate.extraction_error:
        return candidate.extraction_error
    if candidate.compile_error:
        return f"it does not compile: {candidate.compile_error}"
    validation = candidate.validation
    if validation is None:
        return "it was not checked"
    if validation.passed:
        return "it passed every check"
    reasons = validation.reason or "a check failed"
    return f"{reasons} (failed checks: {', '.join(validation.failed)})"


def _shown_lines(candidate: RewardCandidate) -> list[str]:
    """The candidate as the model wrote it: template lines, or its expression."""
    if candidate.mode == "constrained" and candidate.answer:
        lines = [line.strip() for line in candidate.answer.splitlines() if line.strip()]
        return [line for line in lines if line != "end"]
    return [candidate.expression or (candidate.answer or "").strip()[:200] or "(nothing)"]


def _term_lines(candidate: RewardCandidate, shown: list[str]) -> list[str]:
    """One line per term with its returns; template lines name the terms when they align."""
    terms: Sequence[TermReturns] = candidate.terms
    names = shown if len(shown) == len(terms) else [t.expression for t in terms]
    return [
        f"  - {name}: demonstration {_number(t.demo)}, holding still {_number(t.hold)}, "
        f"random actions {_number(t.random)}{_verdict(t)}"
        for name, t in zip(names, terms, strict=True)
    ]


def _verdict(term: TermReturns) -> str:
    """A few words on what a term's returns say (empty when nothing stands out)."""
    if term.demo is None:
        return " (not finite on the demonstration)"
    baselines = [b for b in (term.hold, term.random) if b is not None]
    if term.demo < 0 and (not baselines or term.demo < max(baselines)):
        return " (the demonstration loses reward on it: wrong direction?)"
    if baselines and term.demo <= max(baselines):
        return " (earns no more on the demonstration than without it)"
    return ""


def _score(candidate: RewardCandidate) -> float:
    if candidate.advantage is not None:
        return candidate.advantage
    return -2.0 if candidate.compiled else -3.0


def feedback_text(candidates: Sequence[RewardCandidate], round_index: int, best: int) -> str:
    """The feedback section of the next prompt from round ``round_index``'s candidates: the
    ``best`` most promising ones (largest lead of the demo's return over the baselines)."""
    unique: dict[str, RewardCandidate] = {}
    for candidate in sorted(candidates, key=_score, reverse=True):
        unique.setdefault(candidate.expression or candidate.answer or "", candidate)
    chosen = list(unique.values())[:best]
    if not chosen:
        return ""
    lines = [f"Earlier rewards for this task (round {round_index + 1}) did not pass the check:"]
    for number, candidate in enumerate(chosen, start=1):
        shown = _shown_lines(candidate)
        lines.append(f"Attempt {number}:")
        lines.extend(f"  {line}" for line in shown)
        lines.append(f"  Result: {outcome(candidate)}.")
        if candidate.terms:
            lines.append("  Return of each term:")
            lines.extend(_term_lines(candidate, shown))
    lines.append(
        "A good reward earns clearly more on the demonstration than when holding still or "
        "acting randomly. Write a different, better reward."
    )
    return "\n".join(lines)
