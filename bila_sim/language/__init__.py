"""The caption language: sentences from facts, facts from sentences, and the tokenizers.

`grammar` realises an episode's outcomes as English and Japanese sentences;
`parse` recovers from a sentence which objects and outcome kinds it states (what
the grounded metrics use); `tokenizers` holds the one English and the one
SudachiPy tokenizer that vocabularies, metrics and data cards share.
"""

from bila_sim.language.grammar import LANGS, MAJOR, Caption, describe, display_name, required
from bila_sim.language.parse import mentioned_objects, predicted_kinds, primary_object
from bila_sim.language.tokenizers import english_tokens, japanese_tokenizer_name, japanese_tokens, tokenize

__all__ = [
    "LANGS", "MAJOR", "Caption", "describe", "display_name", "english_tokens", "japanese_tokenizer_name",
    "japanese_tokens", "mentioned_objects", "predicted_kinds", "primary_object", "required", "tokenize",
]
