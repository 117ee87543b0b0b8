"""Japanese facts from Japanese sentences, exactly (`read`) and leniently (`phrase_groups`, `name_pattern`).

The inverse of `bila_sim.language.ja.realise`, compiled from the same lexicon.
`read` drops the 。, replaces every noun phrase by a token
(`bila_sim.language.reading`), cuts the rest at 、 (skipping the connectives
that stand alone there) and matches each segment whole against the openings
and the predicates with every ending and link; a segment without a subject
(が / は) of its own has the previous one. Bands are read by runs, as the
realiser writes them: a band adverb opens a run, a closing link or the ending
ends it and says its band unless the adverb did.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from functools import cache

from bila_sim.facts import STATES
from bila_sim.language.bands import CERTAIN, LIKELY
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
_ENDING_BAND = {e[3:]: band for table in (lexicon.SHORT_ENDINGS, lexicon.LONG_ENDINGS)
                for band, endings in table.items() for e in endings if e[:3] in ("{p}", "{r}") and len(e) > 3}
"""Ending word (after the verb) -> the band it says; a bare verb or ます is certain."""
_CONJECTURES = {e[3:] for e in lexicon.CONJECTURE_ENDINGS}
_CLOSURE_BAND = {t.removeprefix("{v}").rstrip("、"): band for band, links in lexicon.CLOSURES.items() for t in links}
"""Closing link word -> the band of the run it closes."""
_ADVERBS = sorted(((a, band) for band, adverbs in lexicon.BAND_ADVERBS.items() for a in adverbs),
                  key=lambda ab: -len(ab[0]))
_LINK_WORDS = ["ます", "から", "ので", "ため", "ことで", "せいで", "ことにより", "が"]
_SUFFIX = "(?P<suf>" + "|".join(sorted([*_ENDING_BAND, *_CLOSURE_BAND, *_LINK_WORDS], key=len, reverse=True)) + ")?"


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


@dataclass
class _Run:
    """The run of clauses being read: the band its adverb said, and the facts awaiting its band."""

    clauses: Clauses
    adverb: str | None = None
    facts: list[str] = field(default_factory=list)

    def open(self, band: str) -> None:
        """A band adverb: it opens a run; the run before it, left open, was certain."""
        if self.adverb is not None:
            raise CaptionParseError("a band adverb inside a hedged run")
        self.close(CERTAIN)
        self.adverb = band

    def after(self, suffix: str | None, final: bool) -> None:
        """What the word after a clause's verb says of its run: a closing link ends it with its band,
        the sentence's ending with its own (an adverb's, where one opened the run)."""
        closing = _CLOSURE_BAND.get(suffix or "")
        if closing is not None:
            if final or self.adverb not in (None, closing):
                raise CaptionParseError(f"the closing link {suffix!r} there says another band")
            self.close(closing)
        elif final:
            ending = _ENDING_BAND.get(suffix or "", CERTAIN)
            if self.adverb not in (None, ending) and not (self.adverb == LIKELY and suffix in _CONJECTURES):
                raise CaptionParseError(f"the ending {suffix!r} does not go with a {self.adverb} adverb")
            self.close(self.adverb or ending)

    def close(self, band: str) -> None:
        self.clauses.hedge(self.facts, band)
        self.facts, self.adverb = [], None


def _adverb(seg: str) -> tuple[str | None, str]:
    """(band of the band adverb ``seg`` starts with or None, the rest of ``seg``)."""
    for adverb, band in _ADVERBS:
        if seg.startswith(adverb):
            return band, seg[len(adverb):]
    return None, seg


def read(text: str) -> set[str]:
    """The facts of a Japanese caption (`bila_sim.language.parse.caption_facts`)."""
    r = Reader(_language())
    body = _np_regex().sub(lambda m: _noun_phrase(m, r), text.rstrip("。"))
    cl = Clauses(r, target=find_target(r))
    run = _Run(cl)
    segments = body.split("、")
    safe, read_any = False, False
    order: str | None = None  # what the link into the next clause claims
    for index, seg in enumerate(segments):
        final = index == len(segments) - 1
        if seg in lexicon.CONNECTIVES:
            order = order or _CONNECTIVE_ORDER.get(seg)
            continue
        band, seg = _adverb(seg)
        if band is not None:
            run.open(band)
            if not seg:  # said alone, before a comma
                continue
        if not read_any and (said := _safe(seg, cl)) is not None:
            safe = read_any = True
            cl.subject = cl.target
            run.facts += said[0]
            run.after(said[1], final)
            continue
        if not read_any and final and _place(seg, cl):
            if run.adverb is not None:
                raise CaptionParseError("a bare placement is certain: it has no hedge")
            return r.facts
        if _opening(seg, cl):
            cl.subject = cl.target
            continue
        m = re.match(rf"({TOKEN})(が|は)", seg)
        if m:
            subject, seg = r.entity(m.group(1)), seg[m.end():]
            band, seg = _adverb(seg)
            if band is not None:
                run.open(band)
        else:
            subject = cl.subject
        kinds, obj, degree, suffix = _pred(seg)
        # A safe sentence's links join the placement (no outcome) and the target's own states.
        cl.subject, cl.obj = cl.add(kinds, subject, obj, None, degree, order=None if safe else order)
        read_any = True
        run.facts += cl.previous
        run.after(suffix, final)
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


def _safe(seg: str, cl: Clauses) -> tuple[list[str], str | None] | None:
    """Read a safe sentence's first part (up to its predicate's ending or link), facts recorded:
    (its safe and clear facts, which take its band, and the word after its verb); None when it is
    not one."""
    for opening, (comp, verb, cls) in [*(p for ps in lexicon.SAFE.values() for p in ps), *lexicon.CLEAR]:
        m = re.fullmatch(_frame(opening) + _frame(comp) + _forms(verb, cls) + _SUFFIX, seg)
        if not m:
            continue
        target = cl.reader.entity(m.group("t"))
        cl.target = target
        said = [f"safe({target})"]
        if "o" in m.groupdict() and m.group("o"):
            said.append(f"clear({target},{cl.reader.entity(m.group('o'))})")
        cl.reader.facts |= {*said, f"place({target},{place(m.group('p'), cl.reader.language)})"}
        return said, m.group("suf")
    return None


def _place(seg: str, cl: Clauses) -> bool:
    """Read a bare placement (its place fact recorded), a certain sentence; False when it is not one."""
    for opening, (comp, verb, cls) in (p for ps in lexicon.PLACE.values() for p in ps):
        m = re.fullmatch(_frame(opening) + _frame(comp) + _forms(verb, cls) + _SUFFIX, seg)
        if m and _ENDING_BAND.get(m.group("suf") or "", CERTAIN) == CERTAIN:
            target = cl.reader.entity(m.group("t"))
            cl.target = target
            cl.reader.facts.add(f"place({target},{place(m.group('p'), cl.reader.language)})")
            return True
    return False


# ---- lenient readers for model outputs ---------------------------------------------------------

def _lenient(pred: lexicon.Verb) -> tuple[str, int]:
    """A predicate as a loose regex: any words in its slots, maybe a degree word before its verb
    (白いコップに軽く接触し), as the realiser puts one there."""
    comp, verb, cls = pred
    regex, size = lenient(comp, r"[^、。]+?")
    degree = alt((*lexicon.HARD, *lexicon.LIGHT, *lexicon.LIGHT_FUSED))
    return regex + f"{degree}?" + _forms(verb, cls), size + len(conjugate(verb, cls)[0])


def phrase_groups() -> list[PhraseGroup]:
    """The lexicon's outcome phrases as lenient regexes (`bila_sim.language.parse.outcome_phrases`)."""
    openings = [o for ps in lexicon.SAFE.values() for o, _ in ps] + [o for o, _ in lexicon.CLEAR]
    out = [([lenient(o, r"[^、。]+?") for o in openings], {"safe"})]
    groups = [((*lexicon.HIT, *lexicon.HIT_HARD, *lexicon.HIT_LIGHT), {"hit"}), (lexicon.LAND, {"lands_on"})]
    for kind in STATES:
        groups += [((*lexicon.STATE[kind], *lexicon.STATE_CAUSED[kind]), {kind}), (lexicon.FUSED[kind], {"hit", kind})]
    return out + [([_lenient(p) for p in ps], kinds) for ps, kinds in groups]
