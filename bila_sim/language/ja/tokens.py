"""The one Japanese tokenizer that vocabularies, metrics and data cards share.

Japanese has no spaces: SudachiPy in split mode C with its core dictionary
(both ship with ``pip install -e '.[ja]'``; mode C keeps compound nouns such
as ペットボトル whole, as a reader would count them), punctuation and
whitespace (parts of speech 補助記号 and 空白) dropped. The tokenizer is
loaded on first Japanese use, so English-only work never needs SudachiPy.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cache
from importlib import metadata

from bila_sim.errors import MissingDependencyError

_SKIP_POS = ("補助記号", "空白")
"""Sudachi parts of speech that are not words (punctuation, spaces)."""


def japanese_tokens(text: str) -> list[str]:
    """SudachiPy split mode C tokens with the core dictionary, punctuation dropped."""
    return _sudachi()(text)


def japanese_tokenizer_name() -> str:
    """What `japanese_tokens` is, with the versions that decide its tokens (for data cards)."""
    _sudachi()
    return (f"SudachiPy split mode C, core dictionary (sudachipy {metadata.version('sudachipy')}, "
            f"sudachidict-core {metadata.version('sudachidict-core')}); punctuation dropped")


@cache
def _sudachi() -> Callable[[str], list[str]]:
    try:
        from sudachipy import Dictionary, SplitMode
        from sudachipy.errors import SudachiError
    except ImportError:
        raise MissingDependencyError("Japanese needs SudachiPy: pip install -e '.[ja]'") from None
    try:
        tokenizer = Dictionary(dict="core").tokenizer(mode=SplitMode.C)
    except (ImportError, SudachiError):
        raise MissingDependencyError("Japanese needs the SudachiPy core dictionary: pip install -e '.[ja]'") from None

    def split(text: str) -> list[str]:
        return [m.surface() for m in tokenizer.tokenize(text) if m.part_of_speech()[0] not in _SKIP_POS]

    return split
