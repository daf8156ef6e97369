"""Token-level enforcement of the reward template while a transformers model generates.

Owns :class:`TokenTrie` (every vocabulary token's text in a character trie, built once per
tokenizer) and :class:`TemplateLogitsProcessor`, a ``transformers`` logits processor that at
every step lets through only the tokens whose text keeps the answer inside the
:class:`~stages.reward.reward_template.TemplateGrammar`, and only the end-of-sequence token
once the template has reached ``end``. The allowed set of a grammar state is found by
walking the trie and the automaton together (pruning at the first character the grammar
refuses), and is cached per state, so a step costs a dictionary look-up once the states of
a node's answers have been seen. Whatever the model's weights, an answer that ends is a
complete template; one that does not end is cut by ``max_new_tokens``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from stages.reward.reward_template import GrammarState, TemplateGrammar


@dataclass
class _TrieNode:
    children: dict[str, _TrieNode] = field(default_factory=dict)
    token_ids: list[int] = field(default_factory=list)


class TokenTrie:
    """The vocabulary's token texts in a character trie (special tokens left out)."""

    def __init__(self, texts: Sequence[str], skip: set[int]) -> None:
        self.texts = list(texts)
        self.root = _TrieNode()
        for token_id, text in enumerate(self.texts):
            if token_id in skip or not text or not text.isascii():
                continue
            node = self.root
            for char in text:
                node = node.children.setdefault(char, _TrieNode())
            node.token_ids.append(token_id)

    @classmethod
    def from_tokenizer(cls, tokenizer: Any) -> TokenTrie:
        return cls(token_texts(tokenizer), set(tokenizer.all_special_ids))

    def allowed(self, grammar: TemplateGrammar, state: GrammarState) -> list[int]:
        """Ids of the tokens whose whole text the grammar accepts from ``state``."""
        found: list[int] = []
        todo: list[tuple[_TrieNode, GrammarState]] = [(self.root, state)]
        while todo:
            node, at = todo.pop()
            for char, child in node.children.items():
                after = grammar.advance(at, char)
                if after is None:
                    continue
                found.extend(child.token_ids)
                todo.append((child, after))
        return found


def _byte_alphabet() -> dict[str, int]:
    """Byte-level BPE's printable stand-in character for each byte (GPT-2's scheme: the
    printable Latin-1 bytes stand for themselves, the others for code points from 256 up)."""
    kept = [*range(ord("!"), ord("~") + 1), *range(0xA1, 0xAC + 1), *range(0xAE, 0xFF + 1)]
    mapping = {chr(b): b for b in kept}
    extra = 0
    for b in range(256):
        if b not in kept:
            mapping[chr(256 + extra)] = b
            extra += 1
    return mapping


def token_texts(tokenizer: Any) -> list[str]:
    """What each token id adds to a decoded text, leading spaces kept.

    Byte-level BPE vocabularies (GPT-2, SmolLM2, Llama 3) are read through their byte
    alphabet (a token that is part of a multi-byte character gets no text). Others are
    decoded one token after an anchor token, whose own text is cut off: decoding a
    SentencePiece token alone drops its word's leading space.
    """
    size = len(tokenizer)
    pieces = tokenizer.convert_ids_to_tokens(list(range(size)))
    alphabet = _byte_alphabet()
    if any("\u0120" in (p or "") for p in pieces) and all(
        set(p or "") <= alphabet.keys() for p in pieces
    ):
        texts = []
        for piece in pieces:
            try:
                texts.append(bytes(alphabet[c] for c in piece or "").decode("utf-8"))
            except UnicodeDecodeError:
                texts.append("")
        return texts
    anchor = tokenizer.convert_tokens_to_ids(tokenizer.tokenize("a"))[:1]
    base = tokenizer.decode(anchor, clean_up_tokenization_spaces=False)
    pairs = tokenizer.batch_decode(
        [anchor + [i] for i in range(size)], clean_up_tokenization_spaces=False
    )
    return [text[len(base) :] if text.startswith(base) else "" for text in pairs]


class TemplateLogitsProcessor:
    """Masks every token that would leave the template (a ``LogitsProcessor``)."""

    def __init__(
        self, grammar: TemplateGrammar, trie: TokenTrie, prompt_length: int, eos_token_id: int
    ) -> None:
        self.grammar = grammar
        self.trie = trie
        self.prompt_length = prompt_length
        self.eos = eos_token_id
        self.cache: dict[GrammarState, list[int]] = {}
        self.states: dict[tuple[int, ...], GrammarState | None] = {}

    def state_of(self, generated: Sequence[int]) -> GrammarState | None:
        """The grammar state after ``generated`` (None once it ended or left the language);
        each step extends the state of the answer's previous step, kept in ``states``."""
        key = tuple(generated)
        if key in self.states:
            return self.states[key]
        if not key:
            state: GrammarState | None = self.grammar.start()
        else:
            state = self.state_of(key[:-1])
            token_id = key[-1]
            if token_id == self.eos or state is None:
                state = None
            else:
                for char in self.trie.texts[token_id]:
                    state = self.grammar.advance(state, char)
                    if state is None:
                        break
        self.states[key] = state
        return state

    def allowed(self, generated: Sequence[int]) -> list[int]:
        state = self.state_of(generated)
        if state is None or state.final:
            return [self.eos]  # done (or finished earlier): only the end token
        if state not in self.cache:
            self.cache[state] = self.trie.allowed(self.grammar, state) or [self.eos]
        return self.cache[state]

    def __call__(self, input_ids: Any, scores: Any) -> Any:
        import torch

        mask = torch.full_like(scores, float("-inf"))
        for row, ids in enumerate(input_ids.tolist()):
            mask[row, self.allowed(ids[self.prompt_length :])] = 0.0
        return scores + mask
