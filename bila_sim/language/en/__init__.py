"""English: its lexicon, its realiser (future tense, "will ..."), its parser and its tokenizer."""

from bila_sim.language.en import lexicon, parse, realise
from bila_sim.language.en.tokens import english_tokens
from bila_sim.language.registry import Language, Templates

LANGUAGE = Language(
    code="en", name="English", lexicon=lexicon, display_name=lexicon.display_name,
    obstacle=realise.obstacle, sentence=realise.sentence, read=parse.read, fold=parse.fold,
    clauses=parse.clauses, name_pattern=parse.name_pattern,
    phrase_groups=parse.phrase_groups, tokens=english_tokens, separator=" ",
    templates=Templates(lexicon.TEMPLATE, lexicon.OBSTACLE_TEMPLATE, lexicon.CONSEQUENCES))
"""English as `bila_sim.language` registers it."""

__all__ = ["LANGUAGE", "english_tokens"]
