"""English facts from English sentences, exactly (`read`) and leniently (`phrase_groups`, `clauses`, `name_pattern`).

The inverse of `bila_sim.language.en.realise`, compiled from the same lexicon.
`read` lower-cases the sentence, drops a hedge, replaces every noun phrase by
a token (`bila_sim.language.reading`), cuts the rest at the realiser's joiners
and matches each clause whole against the verb phrases; a clause without a
subject of its own takes it from the joiner (the previous subject after "and",
the previous object after "which", the target after an opening). A clause's
band is its modal's (`lexicon.MODAL`), the sentence hedge's, or, for a clause
said without a modal ("and then fall", "causing it to fall"), the previous one's.
"""

from __future__ import annotations

import re
from functools import cache

from bila_sim.facts import STATES
from bila_sim.language.en import lexicon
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

_MODAL_BAND = {m: band for band, modals in lexicon.MODAL.items() for m in modals}
"""Modal -> the band it says."""
_MODAL = "(?P<m>" + alt(_MODAL_BAND) + ")"
_HEDGES = sorted(((h.lower(), band) for band, hedges in lexicon.SENTENCE_HEDGE.items() for h in hedges),
                 key=lambda hb: -len(hb[0]))


def _joiners(templates, word: str | None) -> dict[str, tuple[str | None, str | None]]:
    """Each joiner template's text before its clause (every modal in place of its " will "), with
    (what it claims, the modal it says or None)."""
    out: dict[str, tuple[str | None, str | None]] = {}
    for t in templates:
        head = t.split("{np}")[0]
        for modal in _MODAL_BAND if " will " in head else (None,):
            out[head.replace(" will ", f" {modal} ", 1) if modal else head] = (word, modal)
    return out


_ORDER = (_joiners(lexicon.NEUTRAL_JOINERS, None)
          | _joiners((*lexicon.SEQUENCE_JOINERS, *lexicon.LONG_JOINERS), "then")
          | _joiners(lexicon.CAUSAL_JOINERS, "so")
          | _joiners((", which will {np}",), None) | _joiners((", which will then {np}",), "then")
          | _joiners((*lexicon.SAME_NEUTRAL,), None)
          | _joiners((*lexicon.SAME_SEQUENCE, *lexicon.SAME_LONG), "then")
          | _joiners(lexicon.SAME_CAUSAL, "so"))
"""Joiner -> (what it claims: ``then`` (a sequence word), ``so`` (a causal word) or nothing; its modal)."""
_WHICH = set(_joiners((", which will {np}", ", which will then {np}"), None))
"""Joiners whose clause has the previous clause's object as its subject."""
_SAME = {*lexicon.SAME_NEUTRAL, *lexicon.SAME_SEQUENCE, *lexicon.SAME_LONG, *lexicon.SAME_CAUSAL}
"""Joiners whose clause has the previous clause's subject, unsaid."""
_JOINERS = sorted(set(_ORDER) | {t.split("{s}")[0] for t in lexicon.SAFE_THEN}, key=len, reverse=True)
_SPLIT = re.compile("(" + "|".join(re.escape(j) for j in _JOINERS) + ")")
_CLAUSE_BREAK = re.compile(r",|\b(?:" + "|".join(re.escape(w) for w in lexicon.CLAUSE_WORDS) + r")\b")
_DEGREE = ([(w + " ", "hard") for w in lexicon.HARD_PRE] + [(w + " ", "light") for w in lexicon.LIGHT_PRE])
_DEGREE_POST = ([(w, "hard") for w in lexicon.HARD_POST] + [(w, "light") for w in lexicon.LIGHT_POST])


def fold(text: str) -> str:
    """English is read lower-cased: a sentence's first word is capitalised."""
    return text.lower()


def clauses(text: str) -> list[str]:
    """The clauses of ``text`` (folded, the final stop dropped, cut at commas and `lexicon.CLAUSE_WORDS`)
    that have their own future verb ("the mug will topple over"), spaces normalised."""
    pieces = (" ".join(p.split()) for p in _CLAUSE_BREAK.split(fold(text).rstrip(".")))
    return [p for p in pieces if re.search(r"\b(?:will|might|may|could)\b", p)]


def name_pattern(name: str) -> str:
    """A display name as a whole word in lower-cased text, singular or plural."""
    first, _, rest = name.lower().partition(" ")
    if rest and first in lexicon.COLOUR.values():  # "white ceramic cup" (`lexicon.arrange_attributes`)
        words = alt(w for w in (*lexicon.MATERIAL.values(), *lexicon.COLOUR.values()))
        regex = re.escape(first) + rf"(?: {words})* " + re.escape(rest)
    else:
        regex = re.escape(name.lower())
    return r"(?<![a-z'])" + regex + r"(?:e?s)?(?![a-z])"


def _language() -> Language:
    """English as registered: the shared reading tables (`bila_sim.language.reading`) are cached by it."""
    return get("en")


# ---- noun phrases -----------------------------------------------------------------------------


@cache
def _np_regex() -> re.Pattern[str]:
    """One pattern for every noun phrase the realiser writes (agents first)."""
    en = _language()
    attrs, names_, locs = alt(attribute_words(en)), alt(names(en)), locator_pattern(en)
    agents = alt(a.lower() for forms in lexicon.AGENT.values() for a in forms)
    ordinal_det = alt([f.split("{")[0] for pair in lexicon.ORDINAL.values() for f in pair]
                      + [lexicon.FIRST_OF_TWO.split("{")[0]] + [f.split("{")[0] for f in lexicon.TWO.values()])
    target_pre = alt([f.split("{")[0] for f in (*lexicon.TARGET, *lexicon.TARGET_OBJ)] + ["that "])
    target_post = alt(f.split("}")[1] for f in lexicon.TARGET if not f.endswith("}"))
    inner = [rf"{re.escape(first)} (?:{attrs} )+{re.escape(rest)}" for first, rest in _coloured_names()]
    names_ = "(?:" + "|".join([*inner, names_]) + ")"
    return re.compile(
        rf"(?<![a-z'])(?P<agent>{agents})(?![a-z])"
        rf"|(?<![a-z'])(?P<det>{ordinal_det}|{target_pre})(?P<attrs>(?:{attrs} )*)(?P<name>{names_})"
        rf"(?P<pl>e?s)?(?P<post>{target_post})?(?P<loc>{locs})?(?![a-z])")


@cache
def _coloured_names() -> list[tuple[str, str]]:
    """(colour word, rest) of every display name that starts with a colour of its own ("blue",
    "cigarette box"): the realiser puts the material between them (`lexicon.arrange_attributes`)."""
    out = []
    for name in names(_language()):
        first, _, rest = name.partition(" ")
        if rest and first in lexicon.COLOUR.values():
            out.append((first, rest))
    return out


def _code(det: str, loc: str | None) -> str | None:
    """The locator code a noun phrase states, from its determiner or its locator phrase."""
    if loc:
        return locator_code(loc, _language())
    for code, text in lexicon.TWO.items():
        if det == text.split("{")[0]:
            return code
    if det == lexicon.FIRST_OF_TWO.split("{")[0]:
        return "first"
    for code, pair in lexicon.ORDINAL.items():
        if det in {f.split("{")[0] for f in pair}:
            return code
    return None


def _noun_phrase(m: re.Match[str], r: Reader) -> str:
    if m.group("agent"):
        return agent_token(m.group("agent"), r)
    det, said, attrs = m.group("det") or "", m.group("name"), m.group("attrs") or ""
    if said not in names(r.language):  # "blue cardboard cigarette box": attributes inside the name
        first, rest = next((f, x) for f, x in _coloured_names() if said.startswith(f + " ") and said.endswith(" " + x))
        attrs += said[len(first) + 1: len(said) - len(rest)]
        said = f"{first} {rest}"
    name = names(r.language)[said]
    return noun_phrase(r, name, _code(det, m.group("loc")), attrs, det == "that ")


# ---- verb phrases -----------------------------------------------------------------------------


def _slots(template: str) -> str:
    """A template as a regex: {o} a token or "it" (group o), {a} a token (group a), {d} a destination."""
    regex = re.escape(template)
    regex = regex.replace(re.escape("{o}"), rf"(?P<o>{TOKEN}|it)")
    regex = regex.replace(re.escape("{a}"), rf"(?P<a>{TOKEN})")
    return regex.replace(re.escape("{d}"), alt(dests(_language())))


@cache
def _vps() -> list[tuple[re.Pattern[str], tuple[str, ...], str | None]]:
    """(regex of one verb phrase, kinds it states, degree it states)."""
    out = []

    def add(templates, kinds, degree=None):
        out.extend((re.compile(_slots(t)), kinds, degree) for t in templates)

    add(lexicon.HIT, ("hit",))
    add(lexicon.HIT_HARD, ("hit",), "hard")
    add(lexicon.HIT_LIGHT, ("hit",), "light")
    add(lexicon.LAND, ("lands_on",))
    add(lexicon.PASSIVE_HIT, ("passive",))
    for kind in STATES:
        add((*lexicon.STATE[kind], *lexicon.STATE_CAUSED[kind]), (kind,))
        add(lexicon.FUSED[kind], ("hit", kind))
        add(lexicon.FUSED_PASSIVE[kind], ("passive", kind))
    return out


def _vp(vp: str) -> tuple[tuple[str, ...], str | None, str | None, str | None]:
    """(kinds, object token / "it" / None, agent token of a passive or None, degree) of a verb phrase."""
    degree = None
    for w, d in _DEGREE:
        if vp.startswith(w):
            vp, degree = vp[len(w):], d
            break
    for w, d in sorted(_DEGREE_POST, key=lambda p: -len(p[0])):
        if vp.endswith(w) and degree is None:
            vp, degree = vp[: -len(w)], d
            break
    for regex, kinds, said in _vps():
        m = regex.fullmatch(vp)
        if m:
            groups = m.groupdict()
            return kinds, groups.get("o"), groups.get("a"), said or degree
    raise CaptionParseError(f"not a verb phrase: {vp!r}")


@cache
def place_pattern() -> str:
    """A {p} place as a regex (no groups): a destination, maybe after a board ("lower shelf of the")."""
    boards = alt(w for ws in lexicon.BOARD.values() for w in ws)
    levels = alt(f.split("{b} ")[1].split(" {d}")[0] for f in lexicon.PLACE_BOARD)  # "shelf of the", ...
    return rf"(?:{boards} {levels} )?{alt(dests(_language()))}"


@cache
def _frame(template: str) -> str:
    """An opening / tail / safe / placement template as a regex: {t}, {r}, {o} tokens, {p} a place,
    its " will " any modal (group m)."""
    regex = re.escape(template.lower()).replace(re.escape(" will "), rf" {_MODAL} ", 1)
    for slot in ("t", "r"):
        regex = regex.replace(re.escape("{" + slot + "}"), rf"(?P<{slot}>{TOKEN}|it)")
    regex = regex.replace(re.escape("{o}"), rf"(?P<o>{TOKEN})")
    return regex.replace(re.escape("{p}"), rf"(?P<p>{place_pattern()})")


# ---- sentences --------------------------------------------------------------------------------


def read(text: str) -> set[str]:
    """The facts of an English caption (`bila_sim.language.parse.caption_facts`)."""
    r = Reader(_language())
    body, whole = text.lower().rstrip("."), None
    for hedge, band in _HEDGES:
        if body.startswith(hedge):
            body, whole = body[len(hedge):], band
            break
    body = _np_regex().sub(lambda m: _noun_phrase(m, r), body)
    pieces = _SPLIT.split(body)
    head, rest = pieces[0], list(zip(pieces[1::2], pieces[2::2], strict=True))
    cl = Clauses(r)
    if _place(head, cl, whole):
        if rest:
            raise CaptionParseError(f"a bare placement says nothing more: {text!r}")
        return r.facts
    if _safe(head, cl, whole):
        for joiner, piece in rest:
            subject, vp, band = _subject(piece, cl, joiner, whole)
            cl.subject, cl.obj = cl.add(*_kinds_of(vp, subject), band=band)
        return r.facts
    head = _opening(head, cl)
    subject, vp, band = _subject(head, cl, "", whole)
    vp = _tail(vp, cl)
    cl.subject, cl.obj = cl.add(*_kinds_of(vp, subject), band=band)
    for joiner, piece in rest:
        subject, vp, band = _subject(piece, cl, joiner, whole)
        vp = _tail(vp, cl)
        cl.subject, cl.obj = cl.add(*_kinds_of(vp, subject), order=_ORDER.get(joiner, (None, None))[0], band=band)
    return r.facts


def _kinds_of(vp: str, subject: str):
    kinds, obj, agent, degree = _vp(vp)
    return kinds, subject, obj, agent, degree


def _entity(token: str, cl: Clauses, it: str | None) -> str:
    if token == "it":
        if it is None:
            raise CaptionParseError("'it' with nothing to stand for")
        return it
    return cl.reader.entity(token)


def _band(modal: str | None, cl: Clauses, whole: str | None) -> str:
    """The band of a clause that says ``modal`` (None: none of its own, so the previous clause's),
    under a sentence hedge of band ``whole`` (then every clause says "will" or nothing)."""
    if whole is not None:
        if modal not in (None, "will"):
            raise CaptionParseError(f"{modal!r} under a sentence hedge")
        return whole
    return _MODAL_BAND[modal] if modal else cl.band


def _subject(piece: str, cl: Clauses, joiner: str, whole: str | None) -> tuple[str, str, str]:
    """(subject entity, verb phrase, band) of a clause after ``joiner``."""
    said = _ORDER.get(joiner, (None, None))[1]  # the joiner's own modal
    if joiner in _WHICH:
        return cl.obj, piece.removeprefix("then "), _band(said, cl, whole)
    if joiner in _SAME:
        return cl.subject, piece, _band(None, cl, whole)
    m = re.fullmatch(rf"(?P<s>{TOKEN}|it) (?:{_MODAL} (?:then )?|to )(?P<vp>.*)", piece)
    if not m:
        raise CaptionParseError(f"no subject in {piece!r}")
    it = cl.obj if joiner == ", causing " else cl.target
    return _entity(m.group("s"), cl, it), m.group("vp"), _band(m.group("m") or said, cl, whole)


def _opening(head: str, cl: Clauses) -> str:
    """The head clause without its opening ("when the robot lowers ... onto the desk, ")."""
    cl.target = find_target(cl.reader)
    for templates in lexicon.WHEN.values():
        for t in templates:
            m = re.match(_frame(t) + ", ", head)
            if m:
                cl.place_fact(m.group("t"), m.group("p"))
                return head[m.end():]
    for templates in lexicon.FRONT.values():
        for t in templates:
            m = re.match(_frame(t), head)
            if m:
                cl.place_fact("it", m.group("p"))
                return head[m.end():]
    for opener in lexicon.OPENERS:
        if head.startswith(opener):
            return head[len(opener):]
    return head


def _tail(vp: str, cl: Clauses) -> str:
    for templates in lexicon.TAIL.values():
        for t in templates:
            m = re.search(_frame(t) + "$", vp)
            if m:
                cl.reader.facts.add(f"place({cl.target},{place(m.group('p'), cl.reader.language)})")
                return vp[: m.start()]
    return vp


def _place(head: str, cl: Clauses, whole: str | None) -> bool:
    """Read a bare placement (its place fact recorded); False when the head is not one."""
    for templates in lexicon.PLACE.values():
        for t in templates:
            m = re.fullmatch(_frame(t), head)
            if m:
                if whole is not None or m.group("m") != "will":
                    raise CaptionParseError("a bare placement is certain: it has no hedge")
                target = cl.reader.entity(m.groupdict().get("t") or m.groupdict().get("r"))
                cl.target = target
                cl.reader.facts.add(f"place({target},{place(m.group('p'), cl.reader.language)})")
                return True
    return False


def _safe(head: str, cl: Clauses, whole: str | None) -> bool:
    """Read a safe sentence's head (facts recorded, its band the following clauses may share); False
    when the head is not one."""
    cl.target = find_target(cl.reader)
    clear = None
    for t in lexicon.CLEAR:
        m = re.search("," + _frame(t) + "$", head)
        if m:
            clear, head = cl.reader.entity(m.group("o")), head[: m.start()]
            break
    for templates in lexicon.SAFE.values():
        for t in templates:
            m = re.fullmatch(_frame(t), head)
            if m:
                token = m.groupdict().get("t") or m.groupdict().get("r")
                target = cl.reader.entity(token)
                cl.target = cl.subject = target
                said = [f"safe({target})"] + ([f"clear({target},{clear})"] if clear is not None else [])
                cl.reader.facts |= {*said, f"place({target},{place(m.group('p'), cl.reader.language)})"}
                cl.band = _band(m.group("m"), cl, whole)
                cl.hedge(said, cl.band)
                return True
    return False


# ---- lenient readers for model outputs ---------------------------------------------------------


def _lenient(template: str) -> tuple[str, int]:
    regex, size = lenient(template.lower(), r"[^,.]+?")
    return r"(?<![a-z'])" + regex + r"(?![a-z])", size


def phrase_groups() -> list[PhraseGroup]:
    """The lexicon's outcome phrases as lenient regexes (`bila_sim.language.parse.outcome_phrases`)."""
    safe = [t for ts in lexicon.SAFE.values() for t in ts]
    groups = [(safe, {"safe"}),
              ((*lexicon.HIT, *lexicon.HIT_HARD, *lexicon.HIT_LIGHT, *lexicon.PASSIVE_HIT), {"hit"}),
              (lexicon.LAND, {"lands_on"})]
    for kind in STATES:
        groups += [((*lexicon.STATE[kind], *lexicon.STATE_CAUSED[kind]), {kind}),
                   ((*lexicon.FUSED[kind], *lexicon.FUSED_PASSIVE[kind]), {"hit", kind})]
    return [([_lenient(t) for t in ts], kinds) for ts, kinds in groups]
