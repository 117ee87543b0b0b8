"""The captioners' vocabulary: token <-> id, and the special tokens every model and decoder knows.

At the bottom of bila_model: the models embed `PAD`, decoding starts at `BOS` and stops at `EOS`,
and a run stores its `Vocabulary` (``vocab.json``) beside its weights.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from bila_sim.language import get as get_language

PAD, BOS, EOS, UNK = 0, 1, 2, 3
SPECIALS = ("<pad>", "<bos>", "<eos>", "<unk>")
MAX_TOKENS = 64
"""Longest caption kept (tokens, with <bos> and <eos>); longer ones are cut."""


@dataclass
class Vocabulary:
    """Token <-> id, built from the training split only (other splits map unknowns to <unk>)."""

    tokens: list[str]

    def __post_init__(self) -> None:
        self.index = {t: i for i, t in enumerate(self.tokens)}

    def __len__(self) -> int:
        return len(self.tokens)

    @classmethod
    def build(cls, sentences: list[list[str]], min_count: int = 1) -> Vocabulary:
        counts: dict[str, int] = {}
        for sentence in sentences:
            for token in sentence:
                counts[token] = counts.get(token, 0) + 1
        words = sorted(t for t, c in counts.items() if c >= min_count)
        return cls([*SPECIALS, *words])

    def encode(self, tokens: list[str]) -> list[int]:
        ids = [BOS, *(self.index.get(t, UNK) for t in tokens)][: MAX_TOKENS - 1]
        return [*ids, EOS]

    def decode(self, ids: list[int], lang: str) -> str:
        words = []
        for i in ids:
            if i == EOS:
                break
            if i not in (PAD, BOS):
                words.append(self.tokens[i])
        return get_language(lang).separator.join(words)

    def to_json(self) -> str:
        return json.dumps(self.tokens, ensure_ascii=False)

    @classmethod
    def from_json(cls, text: str) -> Vocabulary:
        return cls(json.loads(text))
