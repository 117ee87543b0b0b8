"""The one English tokenizer that vocabularies, metrics and data cards share.

Lower-cased runs of letters, an apostrophe allowed inside a word ("rubik's" is
one token); punctuation and digits are not words.
"""

from __future__ import annotations

import re

_WORD = re.compile(r"[a-z]+(?:'[a-z]+)?")


def english_tokens(text: str) -> list[str]:
    """Lower-cased words, apostrophes kept inside ("rubik's"); punctuation dropped."""
    return _WORD.findall(text.lower())
