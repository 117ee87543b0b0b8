"""The caption languages: one `Language` per folder of `bila_sim.language`, found here by its code.

Everything that is words of one language (its lexicon, how it writes a sentence
from a plan, how it reads one back, how it cuts text into tokens, the template
captions of the baselines) sits behind a `Language`; the planning of what to
say (`bila_sim.language.grammar`), the exact and lenient readers
(`bila_sim.language.parse`) and the checks against an episode
(`bila_sim.language.truth`) only ever reach a language through `get`. So a new
language is one new folder and one `register` call, and nothing else branches
on a language code. `codes` gives the registered languages in registration
order, the order `describe` writes them in.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType

from bila_sim.errors import UnknownNameError

PhraseGroup = tuple[list[tuple[str, int]], set[str]]
"""(lenient phrase regexes with their specificity, the outcome kinds each states), for the lenient readers."""


@dataclass(frozen=True)
class Templates:
    """The fixed template captions of the data card's baselines, in one language: ``target`` says
    the consequence of the target, ``obstacle`` of the obstacle ({target}, {obstacle} display names,
    {consequence} a phrase of ``consequences``, keyed by outcome kind)."""

    target: str
    obstacle: str
    consequences: dict[str, str]


@dataclass(frozen=True, eq=False)
class Language:
    """One caption language: its words and the functions that write and read its sentences.

    Compared and hashed by identity, so that the readers' caches can be keyed by the language.
    """

    code: str
    """The language code datasets store with each caption ("en")."""
    name: str
    """The language's English name, for reports ("English")."""
    lexicon: ModuleType
    """The tables the planner draws noun phrases from: ``AGENT``, ``TARGET``, ``TARGET_AGAIN``,
    ``COLOUR``, ``MATERIAL``, ``SIZE``, ``BOARD``, ``PLACE_BOARD``, ``ATTRIBUTE_SEPARATOR`` and
    ``SECOND_ATTRIBUTE_P``; the shared readers (`bila_sim.language.reading`) also read ``LOCATOR``
    (the rest are the language's own)."""
    display_name: Callable[[str], str]
    """How a caption names a catalogue entry, ``"hand"`` or ``"forearm"`` (the name known to exist)."""
    obstacle: Callable[..., str]
    """The noun phrase of an obstacle: (`bila_sim.language.grammar.Refs`, instance id, display name,
    display name with the attributes of a first mention, whether said before) -> phrase, its locator
    fact recorded in the refs. (Typed loosely: the planner's types import this module.)"""
    sentence: Callable[..., str]
    """One whole sentence (hedge and final punctuation included) realising a planned
    `bila_sim.language.grammar.Sentence`."""
    read: Callable[[str], set[str]]
    """The facts of a sentence the language's realiser could have written (exact; raises
    `bila_sim.language.reading.CaptionParseError` for any other)."""
    fold: Callable[[str], str]
    """How the lenient readers normalise text before matching phrases (English lower-cases it)."""
    clauses: Callable[[str], list[str]]
    """The clauses with a subject and verb of their own that a sentence says, cut where the realiser's
    joiners start one (what the error analysis counts repeats of; [] where the language does not cut)."""
    name_pattern: Callable[[str], str]
    """A regex that finds a display name in folded text (English: a whole word, plural or not): how
    the lenient readers find the objects a sentence names, and the browse site highlights them."""
    phrase_groups: Callable[[], list[PhraseGroup]]
    """The lexicon's outcome phrases as lenient regexes, for `bila_sim.language.parse.outcome_phrases`."""
    tokens: Callable[[str], list[str]]
    """The tokens of a sentence, as vocabularies, metrics and data cards count them."""
    separator: str
    """What goes between tokens when a model's tokens are joined back into a sentence (" " or "")."""
    templates: Templates


_LANGUAGES: dict[str, Language] = {}


def register(language: Language) -> None:
    """Make ``language`` a caption language (after those registered before it); a code is registered once."""
    if language.code in _LANGUAGES:
        raise ValueError(f"caption language {language.code!r} is registered already")
    _LANGUAGES[language.code] = language


def unregister(code: str) -> Language:
    """Remove a registered language (what a test that registers a toy language restores); returns it."""
    return _LANGUAGES.pop(get(code).code)


def get(code: str) -> Language:
    """The registered language of ``code``; `UnknownNameError` (naming the known codes) for any other."""
    try:
        return _LANGUAGES[code]
    except (KeyError, TypeError):
        raise UnknownNameError("caption language", code, list(_LANGUAGES)) from None


def codes() -> tuple[str, ...]:
    """The registered language codes, in registration order (the order `describe` writes them in)."""
    return tuple(_LANGUAGES)
