"""Japanese: its lexicon, its realiser (non-past, varied endings), its parser and its tokenizer."""

from bila_sim.language.ja import lexicon, parse, realise
from bila_sim.language.ja.tokens import japanese_tokenizer_name, japanese_tokens
from bila_sim.language.registry import Language, Templates

LANGUAGE = Language(
    code="ja", name="Japanese", lexicon=lexicon, display_name=lexicon.display_name,
    obstacle=realise.obstacle, sentence=realise.sentence, read=parse.read, fold=parse.fold,
    clauses=parse.clauses, name_pattern=parse.name_pattern,
    phrase_groups=parse.phrase_groups, tokens=japanese_tokens, separator="",
    templates=Templates(lexicon.TEMPLATE, lexicon.OBSTACLE_TEMPLATE, lexicon.CONSEQUENCES))
"""Japanese as `bila_sim.language` registers it."""

__all__ = ["LANGUAGE", "japanese_tokenizer_name", "japanese_tokens"]
