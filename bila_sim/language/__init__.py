"""The caption language: sentences from facts, facts from sentences, and the tokenizers.

Each caption language is one folder (`bila_sim.language.en`,
`bila_sim.language.ja`: its lexicon, the realiser that writes its sentences,
the parser that reads them back, its tokenizer) and one `Language` in the
registry (`register`, `get`, `codes`). The language-neutral rest is here:
`grammar` plans what a caption says (which outcomes, in what order, which
instance with which locator and attributes) and has each registered language
realise it (`describe`), `naming` names its instances, `bands` says how sure
a caption written from a future's likelihood is (its hedges); `parse` recovers
a caption's facts exactly (`caption_facts`) and reads a model's sentences
leniently (what the grounded metrics use); `relations` holds the spatial and
size words' truth, `truth` checks facts against an episode's record (and a
hedged caption's bands against its likelihood).
"""

from bila_sim.language import en, ja
from bila_sim.language.registry import Language, Templates, codes, get, register, unregister

register(en.LANGUAGE)
register(ja.LANGUAGE)

from bila_sim.language.en import english_tokens  # noqa: E402 - after the languages are registered
from bila_sim.language.grammar import (  # noqa: E402
    FIXED_CONSEQUENCE,
    MAJOR,
    Caption,
    describe,
    display_name,
    required,
    template_caption,
)
from bila_sim.language.ja import japanese_tokenizer_name, japanese_tokens  # noqa: E402
from bila_sim.language.parse import (  # noqa: E402
    CaptionParseError,
    caption_facts,
    involved_objects,
    kind_positions,
    mentioned_objects,
    outcome_phrases,
    parses,
    predicted_kinds,
    primary_object,
    stated_consequences,
)
from bila_sim.language.tokenizers import tokenize  # noqa: E402
from bila_sim.language.truth import false_facts  # noqa: E402

__all__ = [
    "FIXED_CONSEQUENCE", "MAJOR", "Caption", "CaptionParseError", "Language", "Templates",
    "caption_facts", "codes", "describe", "display_name", "english_tokens", "false_facts", "get",
    "involved_objects", "japanese_tokenizer_name", "japanese_tokens", "kind_positions", "mentioned_objects",
    "outcome_phrases", "parses", "predicted_kinds", "primary_object", "register", "required",
    "stated_consequences", "template_caption", "tokenize", "unregister",
]
