"""Japanese facts from Japanese sentences, exactly (`read`) and leniently (`phrase_groups`, `name_pattern`).

The inverse of `bila_sim.language.ja.realise`, compiled from the same lexicon.
`read` drops a hedge and the 。, replaces every noun phrase by a token
(`bila_sim.language.reading`), cuts the rest at 、 (skipping the connectives
that stand alone there) and matches each segment whole against the openings
and the predicates with every ending and link; a segment without a subject
(が / は) of its own has the previous one.
"""

from __future__ import annotations

import re
from functools import cache

from bila_sim.facts import STATES
from bila_sim.language.ja import lexicon
from bila_sim.language.ja.realise import conjugate
from bila_sim.language.reading import (
    TOKEN,
    CaptionParseError,
    Clauses,
    Reader,
    agent_token,
    alt,
    attribute_words,
    dests,
    find_target,
    lenient,
    locator_code,
    locator_pattern,
    names,
    noun_phrase,
    place,
)
from bila_sim.language.registry import Language, PhraseGroup, get

_ANAPHORS = ("その", "同じ")
"""Determiners that point back to the last instance of a name said."""
_ENDING_WORDS = [e.replace("{p}", "") for e in lexicon.ENDINGS if e.startswith("{p}") and e != "{p}"]
_LINK_WORDS = ["ます", "から", "ので", "ため", "ことで", "せいで", "ことにより", "が"]
_SUFFIX = "(?P<suf>" + "|".join(sorted([*_ENDING_WORDS, *_LINK_WORDS], key=len, reverse=True)) + ")?"


def _link_orders() -> tuple[dict[str, str | None], dict[str, str | None]]:
    """(link suffix -> what it claims, connective word -> what it claims), from the lexicon's links:
    ``then`` for a sequence link (〜てから, その後), ``so`` for a causal one (ので, その結果)."""
    suffixes: dict[str, str | None] = {}
    words: dict[str, str | None] = {}
    for links, word in ((lexicon.NEUTRAL_LINKS, None), (lexicon.SEQUENCE_LINKS, "then"),
                        (lexicon.LONG_LINKS, "then"), (lexicon.CAUSAL_LINKS, "so")):
        for link in links:
            head, *connectives = link.split("、")
            suffix = head.split("}")[1]
            if suffix:
                assert suffixes.setdefault(suffix, word) == word, link
            for w in filter(None, connectives):
                assert words.setdefault(w, word) == word, link
    return suffixes, words


_SUFFIX_ORDER, _CONNECTIVE_ORDER = _link_orders()


def fold(text: str) -> str:
    """Japanese is read as written: it has no case."""
    return text


def clauses(text: str) -> list[str]:
    """Japanese sentences are not cut into clauses here (their clauses chain by verb forms, not joiners)."""
    return []


def name_pattern(name: str) -> str:
    """A display name as written: Japanese has no word spaces to bound it."""
    return re.escape(name)


def _language() -> Language:
    """Japanese as registered: the shared reading tables (`bila_sim.language.reading`) are cached by it."""
    return get("ja")


# ---- noun phrases -----------------------------------------------------------------------------


@cache
def _np_regex() -> re.Pattern[str]:
    """One pattern for every noun phrase the realiser writes (agents first)."""
    ja = _language()
    attrs, names_, locs = alt(attribute_words(ja)), alt(names(ja)), locator_pattern(ja)
    agents = alt(a for forms in lexicon.AGENT.values() for a in forms)
    dets = alt([f.split("{")[0] for pair in lexicon.ORDINAL.values() for f in pair]
               + [lexicon.FIRST_OF_TWO.split("{")[0]]
               + [f.split("{")[0] for f in (*lexicon.TARGET, *lexicon.TARGET_OBJ) if f.split("{")[0]]
               + list(_ANAPHORS))
    return re.compile(rf"(?P<agent>{agents})|(?P<det>{dets})?(?P<loc>{locs})?(?P<attrs>(?:{attrs})*)(?P<name>{names_})")


def _code(det: str, loc: str | None) -> str | None:
    """The locator code a noun phrase states, from its determiner or its locator phrase."""
    if loc:
        return locator_code(loc, _language())
    if det == lexicon.FIRST_OF_TWO.split("{")[0]:
        return "first"
    for code, pair in lexicon.ORDINAL.items():
        if det in {f.split("{")[0] for f in pair}:
            return code
    return None


def _noun_phrase(m: re.Match[str], r: Reader) -> str:
    if m.group("agent"):
        return agent_token(m.group("agent"), r)
    det = m.group("det") or ""
    name = names(r.language)[m.group("name")]
    return noun_phrase(r, name, _code(det, m.group("loc")), m.group("attrs") or "", det in _ANAPHORS)


# ---- predicates -------------------------------------------------------------------------------


def _slots(template: str) -> str:
    """A template as a regex: {o} a token (group o), {a} a token (group a), {d} a destination."""
    regex = re.escape(template)
    regex = regex.replace(re.escape("{o}"), rf"(?P<o>{TOKEN})")
    regex = regex.replace(re.escape("{a}"), rf"(?P<a>{TOKEN})")
    return regex.replace(re.escape("{d}"), alt(dests(_language())))


@cache
def _frame(template: str) -> str:
    """An opening / safe template as a regex: {t}, {r}, {o} tokens, {p} a place."""
    boards = alt(w for ws in lexicon.BOARD.values() for w in ws)
    regex = re.escape(template)
    for slot in ("t", "r"):
        regex = regex.replace(re.escape("{" + slot + "}"), rf"(?P<{slot}>{TOKEN}|it)")
    regex = regex.replace(re.escape("{o}"), rf"(?P<o>{TOKEN})")
    return regex.replace(re.escape("{p}"), rf"(?P<p>{alt(dests(_language()))}(?:の{boards})?)")


@cache
def _forms(verb: str, cls: str) -> str:
    renyou, te = conjugate(verb, cls)
    return alt({verb, renyou, te, renyou + "ます"})


@cache
def _preds() -> list[tuple[re.Pattern[str], tuple[str, ...], str | None]]:
    """(regex of one predicate with its ending, kinds, degree it states)."""
    degree = "(?P<deg>" + alt((*lexicon.HARD, *lexicon.LIGHT)) + ")?"
    out = []

    def add(preds, kinds, said=None):
        for comp, verb, cls in preds:
            regex = _slots(comp) + degree + _forms(verb, cls) + _SUFFIX
            out.append((re.compile(regex), kinds, said))

    add(lexicon.HIT, ("hit",))
    add(lexicon.HIT_HARD, ("hit",), "hard")
    add(lexicon.HIT_LIGHT, ("hit",), "light")
    add(lexicon.LAND, ("lands_on",))
    for kind in STATES:
        add((*lexicon.STATE[kind], *lexicon.STATE_CAUSED[kind]), (kind,))
        add(lexicon.FUSED[kind], ("hit", kind))
    return out


def _pred(body: str) -> tuple[tuple[str, ...], str | None, str | None, str | None]:
    """(kinds, object token, degree, link suffix or ending word) of one predicate segment."""
    for regex, kinds, said in _preds():
        m = regex.fullmatch(body)
        if m:
            deg = m.group("deg")
            if deg is not None:
                said = "hard" if deg in lexicon.HARD else "light"
            return kinds, m.groupdict().get("o"), said, m.group("suf")
    raise CaptionParseError(f"not a predicate: {body!r}")


# ---- sentences --------------------------------------------------------------------------------


def read(text: str) -> set[str]:
    """The facts of a Japanese caption (`bila_sim.language.parse.caption_facts`)."""
    r = Reader(_language())
    body = text.rstrip("。")
    for hedge in sorted(lexicon.HEDGE, key=len, reverse=True):
        if body.startswith(hedge):
            body = body[len(hedge):]
            break
    body = _np_regex().sub(lambda m: _noun_phrase(m, r), body)
    cl = Clauses(r, target=find_target(r))
    segments = body.split("、")
    safe = _safe(segments[0], cl)
    if safe:
        cl.subject = cl.target
        segments.pop(0)
    order: str | None = None  # what the link into the next clause claims
    for seg in segments:
        if seg in lexicon.CONNECTIVES:
            order = order or _CONNECTIVE_ORDER.get(seg)
            continue
        if _opening(seg, cl):
            cl.subject = cl.target
            continue
        m = re.match(rf"({TOKEN})(が|は)", seg)
        if m:
            subject, seg = r.entity(m.group(1)), seg[m.end():]
        else:
            subject = cl.subject
        kinds, obj, degree, suffix = _pred(seg)
        # A safe sentence's links join the placement (no outcome) and the target's own states.
        cl.subject, cl.obj = cl.add(kinds, subject, obj, None, degree, order=None if safe else order)
        order = _SUFFIX_ORDER.get(suffix)
    return r.facts


def _opening(seg: str, cl: Clauses) -> bool:
    for templates in lexicon.WHEN.values():
        for t in templates:
            m = re.fullmatch(_frame(t), seg)
            if m:
                cl.place_fact(m.group("t"), m.group("p"))
                return True
    return False


def _safe(seg: str, cl: Clauses) -> bool:
    """Read a safe sentence's first part (up to its predicate's ending or link), facts recorded."""
    for opening, (comp, verb, cls) in [*(p for ps in lexicon.SAFE.values() for p in ps), *lexicon.CLEAR]:
        regex = _frame(opening) + _frame(comp) + _forms(verb, cls) + _SUFFIX
        m = re.fullmatch(regex, seg) or re.fullmatch(regex + rf"({TOKEN})は(.*)", seg)
        if not m:
            continue
        target = cl.reader.entity(m.group("t"))
        cl.target = target
        cl.reader.facts |= {f"safe({target})", f"place({target},{place(m.group('p'), cl.reader.language)})"}
        if "o" in m.groupdict() and m.group("o"):
            cl.reader.facts.add(f"clear({target},{cl.reader.entity(m.group('o'))})")
        return True
    return False


# ---- lenient readers for model outputs ---------------------------------------------------------

def _lenient(pred: lexicon.Verb) -> tuple[str, int]:
    comp, verb, cls = pred
    regex, size = lenient(comp, r"[^、。]+?")
    return regex + _forms(verb, cls), size + len(conjugate(verb, cls)[0])


def phrase_groups() -> list[PhraseGroup]:
    """The lexicon's outcome phrases as lenient regexes (`bila_sim.language.parse.outcome_phrases`)."""
    openings = [o for ps in lexicon.SAFE.values() for o, _ in ps] + [o for o, _ in lexicon.CLEAR]
    out = [([lenient(o, r"[^、。]+?") for o in openings], {"safe"})]
    groups = [((*lexicon.HIT, *lexicon.HIT_HARD, *lexicon.HIT_LIGHT), {"hit"}), (lexicon.LAND, {"lands_on"})]
    for kind in STATES:
        groups += [((*lexicon.STATE[kind], *lexicon.STATE_CAUSED[kind]), {kind}), (lexicon.FUSED[kind], {"hit", kind})]
    return out + [([_lenient(p) for p in ps], kinds) for ps, kinds in groups]
