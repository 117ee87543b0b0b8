"""Tokens of a caption in any registered language: vocabularies, metrics and the data card count these.

Each language brings its one tokenizer (`bila_sim.language.registry.Language.tokens`):
English its word pattern (`bila_sim.language.en.tokens`), Japanese SudachiPy
(`bila_sim.language.ja.tokens`), loaded on first Japanese use.
"""

from __future__ import annotations

from bila_sim.language.registry import get


def tokenize(text: str, lang: str) -> list[str]:
    """The tokens of ``text`` in caption language ``lang`` (a registered code)."""
    return get(lang).tokens(text)
