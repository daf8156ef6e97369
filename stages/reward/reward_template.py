"""The reward template a constrained LLM fills: its grammar, its parse, its expression.

In the constrained mode of the ``transformers`` reward backend the model does not write
code; it fills a small line-oriented template, one reward term per line, then ``end``::

    increase base_x weight 2
    reach q_boom to 0.35 within 0.05 weight 1
    penalize base_wy weight 0.1
    end

Verbs (:data:`VERBS`): ``increase``/``decrease`` reward the per-step change of a feature in
one direction, ``reach`` rewards progress toward a target value outside a tolerance band
(no reward for jitter inside it), ``penalize`` costs the feature's magnitude. The features
are the node's feature names; numbers have a bounded number of digits. The model chooses
every feature, direction, target, tolerance and weight itself.

Owns :class:`TemplateGrammar`, a character-level automaton over that language (what may
follow a prefix; :mod:`stages.reward.constrained_decoding` lifts it to tokens), and
:func:`parse_template` / :func:`template_expression`, which turn a filled template into
terms and one expression text of the safe language. That text is still compiled by
:func:`stages.reward.expression.compile_expression` before anything evaluates it.
"""

from __future__ import annotations

import functools
import re
from collections.abc import Sequence
from dataclasses import dataclass

from stages.reward.derive import number

#: What a line may start with; each option ends with its delimiter so none is a prefix of
#: another, and the automaton knows where a word ends.
VERBS = ("increase", "decrease", "reach", "penalize")
END = "end"
#: Digits before / after the point of each number slot (bounded, so answers are bounded).
WEIGHT_DIGITS = (2, 2)
TARGET_DIGITS = (3, 3)
TOLERANCE_DIGITS = (1, 3)


@dataclass(frozen=True)
class Choice:
    """One of a fixed set of strings (each ending in its delimiter)."""

    options: tuple[str, ...]


@dataclass(frozen=True)
class Number:
    """A decimal number with bounded digits, ended by ``terminator``."""

    signed: bool
    int_digits: int
    frac_digits: int
    terminator: str


Slot = Choice | Number


@dataclass(frozen=True)
class GrammarState:
    """Where a prefix of an answer stands: terms done, the line's verb, slot, partial text."""

    terms: int
    verb: str | None
    slot: int
    buffer: str
    final: bool = False


def _number_prefix_ok(slot: Number, text: str) -> bool:
    """Whether ``text`` (without the terminator) can begin a number of ``slot``."""
    body = text[1:] if slot.signed and text.startswith("-") else text
    whole, _, frac = body.partition(".")
    if not whole.isdigit() and whole != "":
        return False
    if "." in body and (whole == "" or (frac and not frac.isdigit())):
        return False
    return len(whole) <= slot.int_digits and len(frac) <= slot.frac_digits


def _number_complete(slot: Number, text: str) -> bool:
    body = text[1:] if slot.signed and text.startswith("-") else text
    whole, point, frac = body.partition(".")
    return whole.isdigit() and (not point or frac.isdigit()) and _number_prefix_ok(slot, text)


class TemplateGrammar:
    """The template language over one node's feature names, as a character automaton."""

    def __init__(self, feature_names: Sequence[str], max_terms: int) -> None:
        if not feature_names:
            raise ValueError("the reward template needs at least one feature name")
        if max_terms < 1:
            raise ValueError("max_terms must be at least 1")
        self.features = tuple(feature_names)
        self.max_terms = max_terms
        feature = Choice(tuple(f"{name} " for name in self.features))
        weight = Number(False, *WEIGHT_DIGITS, "\n")
        self.programs: dict[str, tuple[Slot, ...]] = {
            verb: (feature, Choice(("weight ",)), weight)
            for verb in ("increase", "decrease", "penalize")
        }
        self.programs["reach"] = (
            feature,
            Choice(("to ",)),
            Number(True, *TARGET_DIGITS, " "),
            Choice(("within ",)),
            Number(False, *TOLERANCE_DIGITS, " "),
            Choice(("weight ",)),
            weight,
        )

    def start(self) -> GrammarState:
        return GrammarState(terms=0, verb=None, slot=0, buffer="")

    def line_options(self, terms: int) -> tuple[str, ...]:
        verbs = tuple(f"{v} " for v in VERBS) if terms < self.max_terms else ()
        return verbs + ((f"{END}\n",) if terms >= 1 else ())

    def advance(self, state: GrammarState, char: str) -> GrammarState | None:
        """The state after ``char``, or None when the language does not allow it there."""
        if state.final:
            return None
        text = state.buffer + char
        if state.verb is None:  # choosing how the line starts
            options = self.line_options(state.terms)
            if text in options:
                if text == f"{END}\n":
                    return GrammarState(state.terms, None, 0, "", final=True)
                return GrammarState(state.terms, text.strip(), 0, "")
            return state_if(text in _prefixes(options), state, text)
        program = self.programs[state.verb]
        slot = program[state.slot]
        if isinstance(slot, Choice):
            if text in slot.options:
                return self._next_slot(state, program)
            return state_if(text in _prefixes(slot.options), state, text)
        if char == slot.terminator:
            if not _number_complete(slot, state.buffer):
                return None
            return self._next_slot(state, program)
        return state_if(_number_prefix_ok(slot, text), state, text)

    def _next_slot(self, state: GrammarState, program: tuple[Slot, ...]) -> GrammarState:
        if state.slot + 1 < len(program):
            return GrammarState(state.terms, state.verb, state.slot + 1, "")
        return GrammarState(state.terms + 1, None, 0, "")

    def run(self, text: str) -> GrammarState | None:
        """The state after all of ``text`` (None if it leaves the language)."""
        state: GrammarState | None = self.start()
        for char in text:
            assert state is not None
            state = self.advance(state, char)
            if state is None:
                return None
        return state


@functools.lru_cache(maxsize=64)
def _prefixes(options: tuple[str, ...]) -> frozenset[str]:
    """Every proper or full prefix of the options (a set look-up per character)."""
    return frozenset(o[:i] for o in options for i in range(1, len(o) + 1))


def state_if(ok: bool, state: GrammarState, text: str) -> GrammarState | None:
    return GrammarState(state.terms, state.verb, state.slot, text) if ok else None


@dataclass(frozen=True)
class TemplateTerm:
    """One filled line of the template."""

    verb: str
    feature: str
    weight: float
    target: float | None = None
    tolerance: float | None = None

    def line(self) -> str:
        if self.verb == "reach":
            return (
                f"reach {self.feature} to {number(self.target or 0.0)} within "
                f"{number(self.tolerance or 0.0)} weight {number(self.weight)}"
            )
        return f"{self.verb} {self.feature} weight {number(self.weight)}"

    def expression(self) -> str:
        """This term in the safe expression language."""
        f, w = self.feature, number(self.weight)
        if self.verb == "increase":
            return f"{w}*({f} - prev_{f})"
        if self.verb == "decrease":
            return f"{w}*(prev_{f} - {f})"
        if self.verb == "penalize":
            return f"-{w}*abs({f})"
        target = float(self.target or 0.0)
        band = number(float(self.tolerance or 0.0))
        before = _distance(f"prev_{f}", target)
        now = _distance(f, target)
        return f"{w}*(max({before} - {band}, 0) - max({now} - {band}, 0))"


def _distance(name: str, target: float) -> str:
    if target < 0:
        return f"abs({name} + {number(-target)})"
    return f"abs({name} - {number(target)})"


_LINE = re.compile(
    r"^(increase|decrease|penalize) (\w+) weight ([0-9.]+)$"
    r"|^reach (\w+) to (-?[0-9.]+) within ([0-9.]+) weight ([0-9.]+)$"
)


@dataclass(frozen=True)
class ParsedTemplate:
    """A filled template's terms, and whether it reached ``end`` (else it was cut)."""

    terms: tuple[TemplateTerm, ...]
    complete: bool


def parse_template(text: str, grammar: TemplateGrammar) -> ParsedTemplate:
    """The terms of a filled template; only text the grammar accepts counts as complete."""
    state = grammar.run(text)
    complete = state is not None and state.final
    terms = []
    for line in text.split("\n"):
        match = _LINE.match(line.strip())
        if match is None:
            continue
        g = match.groups()
        if g[0] is not None and g[1] in grammar.features:
            terms.append(TemplateTerm(g[0], g[1], float(g[2])))
        elif g[3] is not None and g[3] in grammar.features:
            terms.append(TemplateTerm("reach", g[3], float(g[6]), float(g[4]), float(g[5])))
    return ParsedTemplate(tuple(terms), complete)


def template_expression(terms: Sequence[TemplateTerm]) -> str:
    """The reward expression of a filled template: the sum of its terms."""
    if not terms:
        raise ValueError("a reward template needs at least one term")
    text = " + ".join(t.expression() for t in terms)
    return text.replace("+ -", "- ")
