"""The caption language: sentences from facts, facts from sentences, and the tokenizers.

`grammar` realises an episode's outcomes and the head camera's view of its objects
as English and Japanese sentences, with the facts each states (`words` is the
lexicon, `relations` the spatial and size words); `parse` recovers those facts
from a sentence exactly (`caption_facts`), and reads a model's sentences
leniently (what the grounded metrics use); `truth` checks facts against an
episode's record; `tokenizers` holds the one English and the one SudachiPy
tokenizer that vocabularies, metrics and data cards share.
"""

from bila_sim.language.grammar import LANGS, MAJOR, Caption, describe, display_name, required
from bila_sim.language.parse import (
    caption_facts,
    involved_objects,
    kind_positions,
    mentioned_objects,
    parses,
    predicted_kinds,
    primary_object,
    stated_consequences,
)
from bila_sim.language.tokenizers import english_tokens, japanese_tokenizer_name, japanese_tokens, tokenize
from bila_sim.language.truth import false_facts

__all__ = [
    "LANGS", "MAJOR", "Caption", "caption_facts", "describe", "display_name", "english_tokens", "false_facts",
    "involved_objects", "japanese_tokenizer_name", "japanese_tokens", "kind_positions", "mentioned_objects",
    "parses", "predicted_kinds", "primary_object", "required", "stated_consequences", "tokenize",
]
