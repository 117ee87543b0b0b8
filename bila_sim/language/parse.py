"""Facts from sentences: what a caption states, read back from its text alone.

The inverse of `bila_sim.language.grammar`, built from the grammar's own
lexicon (`bila_sim.language.words`), so it reads the captions' language rather
than a paraphrase of it. `caption_facts` recovers a caption's exact fact tuple
(the round trip the tests check on every generated caption); the lenient
readers below it (`mentioned_objects`, `predicted_kinds`) are what the grounded
metrics apply to model outputs (``bila_model.metrics``).

How `caption_facts` reads a sentence: hedges are dropped; every noun phrase is
replaced by a token that carries its canonical instance and the facts its words
state (attributes, locator); the rest is cut into clauses at the grammar's
joiners, and each clause is matched whole against the verb phrases, which give
the outcome kinds; a clause without a subject of its own takes it from the
joiner (the previous subject after "and", the previous object after "which",
the target after an opening).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from functools import cache, lru_cache

from bila_sim.errors import ConfigError
from bila_sim.facts import OUTCOME_KINDS, STATES, Outcome, primary_interaction
from bila_sim.language import words
from bila_sim.language.grammar import LANGS, conjugate, display_name, locator_fact, split_fact
from bila_sim.world.catalog import DESTINATIONS, OBJECTS


class CaptionParseError(ValueError):
    """A sentence the grammar could not have written."""


def _alt(options) -> str:
    """A regex alternation of literal strings, longest first (so a longer name wins)."""
    return "(?:" + "|".join(re.escape(o) for o in sorted(set(options), key=len, reverse=True)) + ")"


# ---- noun phrases -----------------------------------------------------------------------------


@dataclass
class _Reader:
    """What reading one sentence accumulates: tokens for noun phrases and the facts."""

    lang: str
    entities: list[str] = field(default_factory=list)
    last: dict[str, str] = field(default_factory=dict)
    facts: set[str] = field(default_factory=set)

    def token(self, entity: str) -> str:
        self.entities.append(entity)
        return f"#{len(self.entities) - 1}#"

    def entity(self, token: str) -> str:
        return self.entities[int(token.strip("#"))]


def _names(lang: str) -> dict[str, str]:
    """Display name (lower-case in English) -> catalogue name, for every object."""
    return {(display_name(o.name, lang).lower() if lang == "en" else display_name(o.name, lang)): o.name
            for o in OBJECTS}


def _dests(lang: str) -> dict[str, str]:
    return {(display_name(d.name, lang).lower() if lang == "en" else display_name(d.name, lang)): d.name
            for d in DESTINATIONS}


_TARGETS = {o.name for o in OBJECTS if o.role == "target"}


@cache
def _locator_table(lang: str) -> list[tuple[re.Pattern[str], str]]:
    """(regex of one locator phrase, its code or ``rel:`` awaiting the object it names)."""
    table = words.EN_LOCATOR if lang == "en" else words.JA_LOCATOR
    names, dests = _alt(_names(lang)), _alt(_dests(lang))
    out = []
    for code, phrases in table.items():
        for phrase in phrases:
            text = phrase.lower() if lang == "en" else phrase
            regex = re.escape(text).replace(re.escape("{b}"), f"(?P<b>{names})").replace(re.escape("{d}"), dests)
            out.append((re.compile(regex), code))
    return out


def _locator_code(text: str, lang: str) -> str:
    for regex, code in _locator_table(lang):
        m = regex.fullmatch(text)
        if m:
            return f"{code}:{_names(lang)[m.group('b')]}" if "b" in regex.groupindex else code
    raise CaptionParseError(f"not a locator: {text!r}")


def _attribute_words(lang: str) -> dict[str, tuple[str, str]]:
    """Attribute word -> (fact kind, value)."""
    en = lang == "en"
    out = {w: ("colour", k) for k, w in (words.EN_COLOUR if en else words.JA_COLOUR).items()}
    out |= {w: ("material", k) for k, w in (words.EN_MATERIAL if en else words.JA_MATERIAL).items()}
    for k, ws in (words.EN_SIZE if en else words.JA_SIZE).items():
        out |= {w: ("size", k) for w in ws}
    return out


@cache
def _np_regex(lang: str) -> re.Pattern[str]:
    """One pattern for every noun phrase the grammar writes (agents first)."""
    attrs = _alt(_attribute_words(lang))
    names = _alt(_names(lang))
    locs = "|".join(sorted((r.pattern for r, _ in _locator_table(lang)), key=len, reverse=True)).replace("?P<b>", "")
    if lang == "en":
        agents = _alt(a.lower() for forms in words.EN_AGENT.values() for a in forms)
        ordinal_det = _alt([f.split("{")[0] for pair in words.EN_ORDINAL.values() for f in pair]
                           + [words.EN_FIRST_OF_TWO.split("{")[0]] + [f.split("{")[0] for f in words.EN_TWO.values()])
        target_pre = _alt([f.split("{")[0] for f in (*words.EN_TARGET, *words.EN_TARGET_OBJ)] + ["that "])
        target_post = _alt(f.split("}")[1] for f in words.EN_TARGET if not f.endswith("}"))
        return re.compile(
            rf"(?<![a-z'])(?P<agent>{agents})(?![a-z])"
            rf"|(?<![a-z'])(?P<det>{ordinal_det}|{target_pre})(?P<attrs>(?:{attrs} )*)(?P<name>{names})"
            rf"(?P<pl>e?s)?(?P<post>{target_post})?(?P<loc>{locs})?(?![a-z])")
    agents = _alt(a for forms in words.JA_AGENT.values() for a in forms)
    dets = _alt([f.split("{")[0] for pair in words.JA_ORDINAL.values() for f in pair]
                + [words.JA_FIRST_OF_TWO.split("{")[0]]
                + [f.split("{")[0] for f in (*words.JA_TARGET, *words.JA_TARGET_OBJ) if f.split("{")[0]]
                + ["その", "同じ"])
    return re.compile(rf"(?P<agent>{agents})|(?P<det>{dets})?(?P<loc>{locs})?(?P<attrs>(?:{attrs})*)(?P<name>{names})")


def _split_attrs(text: str, lang: str) -> list[tuple[str, str]]:
    table = _attribute_words(lang)
    out = []
    rest = text.strip()
    while rest:
        for w in sorted(table, key=len, reverse=True):
            if rest.startswith(w):
                out.append(table[w])
                rest = rest[len(w):].strip()
                break
        else:
            raise CaptionParseError(f"not attributes: {text!r}")
    return out


def _noun_phrase(m: re.Match[str], r: _Reader) -> str:
    """The token for one matched noun phrase; records the facts its words state."""
    en = r.lang == "en"
    if m.group("agent"):
        forms = words.EN_AGENT if en else words.JA_AGENT
        agent = next(k for k, v in forms.items() if m.group("agent") in {f.lower() if en else f for f in v})
        return r.token(agent)
    det = m.group("det") or ""
    name = _names(r.lang)[m.group("name")]
    code = _code(det, m.group("loc"), name, r.lang)
    if det in (("that ",) if en else ("その", "同じ")) and name in r.last:
        return r.token(r.last[name])
    if code is None and not m.group("attrs") and name in r.last:
        entity = r.last[name]
    else:
        entity = name if code is None else f"{name}@{code}"
    if code is not None:
        r.facts.add(locator_fact(name, code))
    for kind, value in _split_attrs(m.group("attrs") or "", r.lang):
        r.facts.add(f"{kind}({entity},{value})")
    r.last[name] = entity
    return r.token(entity)


def _code(det: str, loc: str | None, name: str, lang: str) -> str | None:
    """The locator code a noun phrase states, from its determiner or its locator phrase."""
    if loc:
        return _locator_code(loc, lang)
    en = lang == "en"
    if en:
        for code, text in words.EN_TWO.items():
            if det == text.split("{")[0]:
                return code
        if det == words.EN_FIRST_OF_TWO.split("{")[0]:
            return "first"
    elif det == words.JA_FIRST_OF_TWO.split("{")[0]:
        return "first"
    for code, pair in (words.EN_ORDINAL if en else words.JA_ORDINAL).items():
        if det in {f.split("{")[0] for f in pair}:
            return code
    return None


def _tokenise(text: str, r: _Reader) -> str:
    return _np_regex(r.lang).sub(lambda m: _noun_phrase(m, r), text)


# ---- verb phrases -----------------------------------------------------------------------------

_TOKEN = r"#\d+#"


def _slots(template: str, lang: str) -> str:
    """A template as a regex: {o} a token or "it" (group o), {a} a token (group a), {d} a destination."""
    dests = _alt(_dests(lang))
    regex = re.escape(template)
    regex = regex.replace(re.escape("{o}"), rf"(?P<o>{_TOKEN}|it)" if lang == "en" else rf"(?P<o>{_TOKEN})")
    regex = regex.replace(re.escape("{a}"), rf"(?P<a>{_TOKEN})")
    return regex.replace(re.escape("{d}"), dests)


@cache
def _en_vps() -> list[tuple[re.Pattern[str], tuple[str, ...], str | None]]:
    """(regex of one English verb phrase, kinds it states, degree it states)."""
    out = []

    def add(templates, kinds, degree=None):
        out.extend((re.compile(_slots(t, "en")), kinds, degree) for t in templates)

    add((*words.EN_HIT, *words.EN_LAND[:0]), ("hit",))
    add(words.EN_HIT_HARD, ("hit",), "hard")
    add(words.EN_HIT_LIGHT, ("hit",), "light")
    add(words.EN_LAND, ("lands_on",))
    add(words.EN_PASSIVE_HIT, ("passive",))
    for kind in STATES:
        add((*words.EN_STATE[kind], *words.EN_STATE_CAUSED[kind]), (kind,))
        add(words.EN_FUSED[kind], ("hit", kind))
        add(words.EN_FUSED_PASSIVE[kind], ("passive", kind))
    return out


_EN_DEGREE = ([(w + " ", "hard") for w in words.EN_HARD_PRE] + [(w + " ", "light") for w in words.EN_LIGHT_PRE])
_EN_DEGREE_POST = ([(w, "hard") for w in words.EN_HARD_POST] + [(w, "light") for w in words.EN_LIGHT_POST])


def _en_vp(vp: str) -> tuple[tuple[str, ...], str | None, str | None, str | None]:
    """(kinds, object token / "it" / None, agent token of a passive or None, degree) of a verb phrase."""
    degree = None
    for w, d in _EN_DEGREE:
        if vp.startswith(w):
            vp, degree = vp[len(w):], d
            break
    for w, d in sorted(_EN_DEGREE_POST, key=lambda p: -len(p[0])):
        if vp.endswith(w) and degree is None:
            vp, degree = vp[: -len(w)], d
            break
    for regex, kinds, said in _en_vps():
        m = regex.fullmatch(vp)
        if m:
            groups = m.groupdict()
            return kinds, groups.get("o"), groups.get("a"), said or degree
    raise CaptionParseError(f"not a verb phrase: {vp!r}")


def _place(text: str, lang: str) -> str:
    """The place fact's destination for a {p} phrase ("upper board of the two-tier shelf")."""
    dests = _dests(lang)
    if text in dests:
        return dests[text]
    boards = {w: code for code, ws in (words.EN_BOARD if lang == "en" else words.JA_BOARD).items() for w in ws}
    for template in (words.EN_PLACE_BOARD if lang == "en" else words.JA_PLACE_BOARD):
        regex = re.escape(template).replace(re.escape("{b}"), f"(?P<b>{_alt(boards)})")
        regex = regex.replace(re.escape("{d}"), f"(?P<d>{_alt(dests)})")
        m = re.fullmatch(regex, text)
        if m:
            return f"{dests[m.group('d')]}:{boards[m.group('b')]}"
    raise CaptionParseError(f"not a place: {text!r}")


def _place_regex(lang: str) -> str:
    dests = _alt(_dests(lang))
    boards = _alt(w for ws in (words.EN_BOARD if lang == "en" else words.JA_BOARD).values() for w in ws)
    if lang == "en":
        return rf"(?P<p>(?:{boards} (?:board|shelf) of the )?{dests})"
    return rf"(?P<p>{dests}(?:の{boards})?)"


def _frame(template: str, lang: str) -> str:
    """An opening / tail / safe template as a regex: {t}, {r}, {o} tokens, {p} a place."""
    regex = re.escape(template.lower() if lang == "en" else template)
    for slot in ("t", "r"):
        regex = regex.replace(re.escape("{" + slot + "}"), rf"(?P<{slot}>{_TOKEN}|it)")
    regex = regex.replace(re.escape("{o}"), rf"(?P<o>{_TOKEN})")
    return regex.replace(re.escape("{p}"), _place_regex(lang))


# ---- English sentences ------------------------------------------------------------------------

_EN_JOINERS = sorted({t.split("{np}")[0] for t in (*words.EN_NEUTRAL_JOINERS, *words.EN_SEQUENCE_JOINERS,
                                                    *words.EN_CAUSAL_JOINERS)}
                     | {", which will then ", ", which will ", " and then ", " and "}
                     | {t.split("{s}")[0] for t in words.EN_SAFE_THEN}, key=len, reverse=True)
_EN_SPLIT = re.compile("(" + "|".join(re.escape(j) for j in _EN_JOINERS) + ")")


@dataclass
class _Clauses:
    """The subject and object of the clause read last, for the next clause's omitted parts."""

    reader: _Reader
    target: str | None = None
    subject: str | None = None
    obj: str | None = None

    def add(self, kinds: tuple[str, ...], subject: str, obj: str | None, agent: str | None, degree: str | None):
        """Record one clause's facts; returns the (subject, object) a following clause may refer to."""
        r = self.reader
        obj = self.obj if obj == "it" else r.entity(obj) if obj and obj.startswith("#") else obj
        grammatical = (subject, obj)
        if kinds[0] == "passive":
            subject, obj = r.entity(agent), subject
            kinds = ("hit", *kinds[1:])
            grammatical = (obj, None)
        for kind in kinds:
            if kind == "hit":
                kind = "hit" if subject in ("hand", "forearm") or _bare(subject) in _TARGETS else "knocks"
                r.facts.add(f"{kind}({subject},{obj})")
            elif kind == "lands_on":
                r.facts.add(f"lands_on({subject},{obj})")
            else:
                r.facts.add(f"{kind}({obj if len(kinds) > 1 else subject})")
        if degree is not None:
            r.facts.add(f"{degree}({subject},{obj})")
        return grammatical


def _bare(entity: str | None) -> str:
    return (entity or "").split("@")[0]


def _en_facts(text: str) -> set[str]:
    r = _Reader("en")
    body = text.lower().rstrip(".")
    for hedge in sorted(words.EN_HEDGE, key=len, reverse=True):
        if body.startswith(hedge.lower()):
            body = body[len(hedge):]
            break
    body = _tokenise(body, r)
    pieces = _EN_SPLIT.split(body)
    head, rest = pieces[0], list(zip(pieces[1::2], pieces[2::2], strict=True))
    cl = _Clauses(r)
    if _en_safe(head, cl):
        for joiner, piece in rest:
            subject, vp = _en_subject(piece, cl, joiner)
            cl.subject, cl.obj = cl.add(*_kinds_of(vp, subject))
        return r.facts
    head = _en_opening(head, cl)
    subject, vp = _en_subject(head, cl, "")
    vp = _en_tail(vp, cl)
    cl.subject, cl.obj = cl.add(*_kinds_of(vp, subject))
    for joiner, piece in rest:
        subject, vp = _en_subject(piece, cl, joiner)
        vp = _en_tail(vp, cl)
        cl.subject, cl.obj = cl.add(*_kinds_of(vp, subject))
    return r.facts


def _kinds_of(vp: str, subject: str):
    kinds, obj, agent, degree = _en_vp(vp)
    return kinds, subject, obj, agent, degree


def _entity(token: str, cl: _Clauses, it: str | None) -> str:
    if token == "it":
        if it is None:
            raise CaptionParseError("'it' with nothing to stand for")
        return it
    return cl.reader.entity(token)


def _en_subject(piece: str, cl: _Clauses, joiner: str) -> tuple[str, str]:
    """(subject entity, verb phrase) of a clause after ``joiner``."""
    if joiner in (", which will ", ", which will then "):
        return cl.obj, piece.removeprefix("then ")
    if joiner in (" and ", " and then "):
        return cl.subject, piece
    m = re.fullmatch(rf"({_TOKEN}|it) (?:will (?:then )?|to )(.*)", piece)
    if not m:
        raise CaptionParseError(f"no subject in {piece!r}")
    it = cl.obj if joiner == ", causing " else cl.target
    return _entity(m.group(1), cl, it), m.group(2)


def _en_opening(head: str, cl: _Clauses) -> str:
    """The head clause without its opening ("when the robot lowers ... onto the desk, ")."""
    cl.target = _find_target(cl.reader)
    for templates in words.EN_WHEN.values():
        for t in templates:
            m = re.match(_frame(t, "en") + ", ", head)
            if m:
                _place_fact(cl, m.group("t"), m.group("p"), "en")
                return head[m.end():]
    return head


def _find_target(r: _Reader) -> str | None:
    return next((e for e in r.entities if e in _TARGETS), None)


def _place_fact(cl: _Clauses, token: str, place: str, lang: str) -> None:
    target = cl.target if token == "it" else cl.reader.entity(token)
    cl.reader.facts.add(f"place({target},{_place(place, lang)})")


def _en_tail(vp: str, cl: _Clauses) -> str:
    for templates in words.EN_TAIL.values():
        for t in templates:
            m = re.search(_frame(t, "en") + "$", vp)
            if m:
                cl.reader.facts.add(f"place({cl.target},{_place(m.group('p'), 'en')})")
                return vp[: m.start()]
    return vp


def _en_safe(head: str, cl: _Clauses) -> bool:
    """Read a safe sentence's head (facts recorded); False when the head is not one."""
    cl.target = _find_target(cl.reader)
    clear = None
    for t in words.EN_CLEAR:
        m = re.search("," + _frame(t, "en") + "$", head)
        if m:
            clear, head = cl.reader.entity(m.group("o")), head[: m.start()]
            break
    for templates in words.EN_SAFE.values():
        for t in templates:
            m = re.fullmatch(_frame(t, "en"), head)
            if m:
                token = m.groupdict().get("t") or m.groupdict().get("r")
                target = cl.reader.entity(token)
                cl.target = cl.subject = target
                cl.reader.facts |= {f"safe({target})", f"place({target},{_place(m.group('p'), 'en')})"}
                if clear is not None:
                    cl.reader.facts.add(f"clear({target},{clear})")
                return True
    return False


# ---- Japanese sentences -----------------------------------------------------------------------

_JA_ENDING_WORDS = [e.replace("{p}", "") for e in words.JA_ENDINGS if e.startswith("{p}") and e != "{p}"]
_JA_LINK_WORDS = ["ます", "から", "ので", "ため", "ことで", "せいで", "ことにより", "が"]
_JA_SUFFIX = "(?:" + "|".join(sorted([*_JA_ENDING_WORDS, *_JA_LINK_WORDS],
                                     key=len, reverse=True)) + ")?"


def _ja_forms(verb: str, cls: str) -> str:
    renyou, te = conjugate(verb, cls)
    return _alt({verb, renyou, te, renyou + "ます"})


@cache
def _ja_preds() -> list[tuple[re.Pattern[str], tuple[str, ...], str | None]]:
    """(regex of one Japanese predicate with its ending, kinds, degree it states)."""
    degree = "(?P<deg>" + _alt((*words.JA_HARD, *words.JA_LIGHT)) + ")?"
    out = []

    def add(preds, kinds, said=None):
        for comp, verb, cls in preds:
            regex = _slots(comp, "ja") + degree + _ja_forms(verb, cls) + _JA_SUFFIX
            out.append((re.compile(regex), kinds, said))

    add(words.JA_HIT, ("hit",))
    add(words.JA_HIT_HARD, ("hit",), "hard")
    add(words.JA_HIT_LIGHT, ("hit",), "light")
    add(words.JA_LAND, ("lands_on",))
    for kind in STATES:
        add((*words.JA_STATE[kind], *words.JA_STATE_CAUSED[kind]), (kind,))
        add(words.JA_FUSED[kind], ("hit", kind))
    return out


def _ja_pred(body: str) -> tuple[tuple[str, ...], str | None, str | None]:
    for regex, kinds, said in _ja_preds():
        m = regex.fullmatch(body)
        if m:
            deg = m.group("deg")
            if deg is not None:
                said = "hard" if deg in words.JA_HARD else "light"
            return kinds, m.groupdict().get("o"), said
    raise CaptionParseError(f"not a predicate: {body!r}")


def _ja_facts(text: str) -> set[str]:
    r = _Reader("ja")
    body = text.rstrip("。")
    for hedge in sorted(words.JA_HEDGE, key=len, reverse=True):
        if body.startswith(hedge):
            body = body[len(hedge):]
            break
    body = _tokenise(body, r)
    cl = _Clauses(r, target=_find_target(r))
    segments = [s for s in body.split("、") if s not in words.JA_CONNECTIVES]
    first = segments.pop(0)
    if _ja_safe(first, cl):
        cl.subject = cl.target
    else:
        segments.insert(0, first)
    for seg in segments:
        if _ja_opening(seg, cl):
            cl.subject = cl.target
            continue
        m = re.match(rf"({_TOKEN})(が|は)", seg)
        if m:
            subject, seg = r.entity(m.group(1)), seg[m.end():]
        else:
            subject = cl.subject
        kinds, obj, degree = _ja_pred(seg)
        cl.subject, cl.obj = cl.add(kinds, subject, obj, None, degree)
    return r.facts


def _ja_opening(seg: str, cl: _Clauses) -> bool:
    for templates in words.JA_WHEN.values():
        for t in templates:
            m = re.fullmatch(_frame(t, "ja"), seg)
            if m:
                _place_fact(cl, m.group("t"), m.group("p"), "ja")
                return True
    return False


def _ja_safe(seg: str, cl: _Clauses) -> bool:
    """Read a safe sentence's first part (up to its predicate's ending or link), facts recorded."""
    links = _JA_SUFFIX
    for opening, (comp, verb, cls) in [*(p for ps in words.JA_SAFE.values() for p in ps), *words.JA_CLEAR]:
        renyou, te = conjugate(verb, cls)
        forms = _alt({verb, renyou, te, renyou + "ます"})
        regex = _frame(opening, "ja") + _frame(comp, "ja") + forms + links
        m = re.fullmatch(regex, seg) or re.fullmatch(regex + rf"({_TOKEN})は(.*)", seg)
        if not m:
            continue
        target = cl.reader.entity(m.group("t"))
        cl.target = target
        cl.reader.facts |= {f"safe({target})", f"place({target},{_place(m.group('p'), 'ja')})"}
        if "o" in m.groupdict() and m.group("o"):
            cl.reader.facts.add(f"clear({target},{cl.reader.entity(m.group('o'))})")
        return True
    return False


def caption_facts(text: str, lang: str) -> tuple[str, ...]:
    """The sorted facts a caption states (`bila_sim.language.grammar`'s format), from its text alone;
    raises `CaptionParseError` for a sentence the grammar could not have written."""
    if lang not in LANGS:
        raise ConfigError(f"unknown language {lang!r}; use one of {', '.join(LANGS)}")
    return tuple(sorted(_en_facts(text) if lang == "en" else _ja_facts(text)))


# ---- lenient readers for model outputs ---------------------------------------------------------


def _pattern(name: str) -> re.Pattern[str]:
    """A display name as a whole word, plural allowed ("apple", "apples", not "pineapple")."""
    return re.compile(r"(?<![a-z'])" + re.escape(display_name(name, "en").lower()) + r"(?:e?s)?(?![a-z])")


_OBJECT_NAMES = sorted((o.name for o in OBJECTS), key=lambda n: -len(display_name(n, "en")))
_EN_PATTERNS = {n: _pattern(n) for n in _OBJECT_NAMES}
_JA_ORDER = sorted((o.name for o in OBJECTS), key=lambda n: -len(display_name(n, "ja")))


def mentioned_objects(text: str, lang: str) -> set[str]:
    """Catalogue names of the objects a caption mentions, longest display name first, so that
    the words of one name are never counted again as part of another."""
    rest = text.lower() if lang == "en" else text
    found = set()
    for name in _OBJECT_NAMES if lang == "en" else _JA_ORDER:
        if lang == "en":
            rest, n = _EN_PATTERNS[name].subn("#", rest)
        else:
            n = rest.count(display_name(name, "ja"))
            rest = rest.replace(display_name(name, "ja"), "#")
        if n:
            found.add(name)
    return found


_PLACEHOLDER = re.compile(r"\{(\w)\}")


def _lenient(template: str, lang: str) -> tuple[str, int]:
    """A template as a loose regex (any words in a slot) and its specificity (literal characters)."""
    parts = _PLACEHOLDER.split(template.lower() if lang == "en" else template)
    slot = r"[^,.]+?" if lang == "en" else r"[^、。]+?"
    regex = re.escape(parts[0]) + "".join(slot + re.escape(parts[k + 1]) for k in range(1, len(parts), 2))
    # A slot at either end is dropped with the space beside it ("hit {o}" is "hit", then any words).
    regex = regex.removeprefix(slot).removesuffix(slot)
    space = re.escape(" ")
    while regex.startswith(space):
        regex = regex[len(space):]
    while regex.endswith(space):
        regex = regex[:-len(space)]
    if lang == "en":
        regex = r"(?<![a-z'])" + regex + r"(?![a-z])"
    return regex, sum(len(p.strip()) for p in parts[0::2])


def _ja_lenient(pred: tuple[str, str, str]) -> tuple[str, int]:
    comp, verb, cls = pred
    regex, size = _lenient(comp, "ja")
    return regex + _ja_forms(verb, cls), size + len(conjugate(verb, cls)[0])


def _phrase_groups(lang: str) -> list[tuple[list[tuple[str, int]], set[str]]]:
    """(phrase regexes with their specificity, kinds each one states), from the lexicon."""
    w = words
    if lang == "en":
        safe = [t for ts in w.EN_SAFE.values() for t in ts]
        groups = [(safe, {"safe"}), ((*w.EN_HIT, *w.EN_HIT_HARD, *w.EN_HIT_LIGHT, *w.EN_PASSIVE_HIT), {"hit"}),
                  (w.EN_LAND, {"lands_on"})]
        for kind in STATES:
            groups += [((*w.EN_STATE[kind], *w.EN_STATE_CAUSED[kind]), {kind}),
                       ((*w.EN_FUSED[kind], *w.EN_FUSED_PASSIVE[kind]), {"hit", kind})]
        return [([_lenient(t, "en") for t in ts], kinds) for ts, kinds in groups]
    openings = [o for ps in w.JA_SAFE.values() for o, _ in ps] + [o for o, _ in w.JA_CLEAR]
    out = [([_lenient(o, "ja") for o in openings], {"safe"})]
    groups = [((*w.JA_HIT, *w.JA_HIT_HARD, *w.JA_HIT_LIGHT), {"hit"}), (w.JA_LAND, {"lands_on"})]
    for kind in STATES:
        groups += [((*w.JA_STATE[kind], *w.JA_STATE_CAUSED[kind]), {kind}), (w.JA_FUSED[kind], {"hit", kind})]
    return out + [([_ja_lenient(p) for p in ps], kinds) for ps, kinds in groups]


@cache
def outcome_phrases(lang: str) -> tuple[tuple[re.Pattern[str], frozenset[str]], ...]:
    """Every outcome phrase of the lexicon as a lenient pattern with the kinds it states, most
    specific first: a reader blanks out a phrase it found, so that its words are not read again
    as part of a shorter one. What `predicted_kinds` reads a model's sentence with, and what the
    episode browser marks in a caption."""
    table: dict[str, tuple[int, set[str]]] = {}
    for phrases, kinds in _phrase_groups(lang):
        for regex, size in phrases:
            table[regex] = (size, table.get(regex, (size, set()))[1] | kinds)
    ranked = sorted(table.items(), key=lambda item: -item[1][0])
    return tuple((re.compile(regex), frozenset(kinds)) for regex, (_, kinds) in ranked)


@lru_cache(maxsize=4096)
def _exact_facts(text: str, lang: str) -> tuple[tuple[str, tuple[str, ...]], ...] | None:
    """(kind, arguments) of every fact of a sentence the grammar could have written, else None.
    Cached: a metric reads each sentence with several readers, and each would parse it again."""
    try:
        facts = caption_facts(text, lang)
    except CaptionParseError:
        return None
    return tuple((kind, tuple(args)) for kind, args in map(split_fact, facts))


def parses(text: str, lang: str) -> bool:
    """Whether the grammar could have written ``text`` (then every reader below is exact)."""
    return _exact_facts(text, lang) is not None


def involved_objects(text: str, lang: str) -> set[str]:
    """Catalogue names of the objects a sentence says something happens to or with (the subjects
    and objects of the outcomes it states), not those it only names to say where another is
    ("the apple behind the book") or that it stays untouched. Exact for a sentence the grammar
    could have written; for any other (a model's), every object it mentions
    (`mentioned_objects`) when it states any outcome, none when it states none."""
    facts = _exact_facts(text, lang)
    if facts is None:
        return mentioned_objects(text, lang) if predicted_kinds(text, lang) - {"safe"} else set()
    names = {a.partition("@")[0] for kind, args in facts if kind in OUTCOME_KINDS for a in args}
    return names & set(_OBJECT_NAMES)


def stated_consequences(text: str, lang: str) -> set[tuple[str, str]]:
    """(catalogue name, kind) of every change of state a sentence states (``tips_over``,
    ``falls_off``, ``rolls``, ``pushed``). Exact for a sentence the grammar could have written;
    for any other, whose clauses cannot be trusted to say of what, every state kind it states
    is taken as said of every object it mentions: an unreadable claim costs precision."""
    facts = _exact_facts(text, lang)
    if facts is not None:
        return {(args[0].partition("@")[0], kind) for kind, args in facts if kind in STATES and args}
    kinds = predicted_kinds(text, lang) & set(STATES)
    return {(name, kind) for name in mentioned_objects(text, lang) for kind in kinds}


def kind_positions(text: str, lang: str) -> dict[str, int]:
    """Where in ``text`` each outcome kind is first stated (character offset of its phrase), read
    by the lexicon's phrases (most specific first, each found phrase blanked out); a fused phrase
    ("knock over") gives its kinds one position. The order the sentence tells events in, and the
    kinds `predicted_kinds` reads in a sentence the grammar could not have written."""
    rest = text.lower() if lang == "en" else text
    first: dict[str, int] = {}
    for pattern, kinds in outcome_phrases(lang):
        for m in pattern.finditer(rest):
            for kind in kinds:
                first[kind] = min(first.get(kind, m.start()), m.start())
        rest = pattern.sub(lambda m: "#" * len(m.group()), rest)  # same length: offsets stay put
    return first


def predicted_kinds(text: str, lang: str) -> set[str]:
    """The outcome kinds a sentence states: "hit" (any contact, knocks included), "lands_on",
    "tips_over", "falls_off", "rolls", "pushed", and "safe" for a no-contact sentence.

    Exact (from `caption_facts`) for a sentence the grammar could have written; any other
    (a model's) is read leniently, by the lexicon's phrases wherever they occur."""
    if lang not in LANGS:
        raise ConfigError(f"unknown language {lang!r}; use one of {', '.join(LANGS)}")
    facts = _exact_facts(text, lang)
    if facts is not None:
        return {"hit" if kind == "knocks" else kind for kind, _ in facts if kind in (*OUTCOME_KINDS, "safe")}
    return set(kind_positions(text, lang))


def primary_object(outcomes: list[Outcome], names: dict[int, str]) -> str | None:
    """Catalogue name of the obstacle of the primary interaction, the one every caption names;
    ``None`` when nothing is touched."""
    i = primary_interaction(outcomes)
    return None if i is None else names[outcomes[i].object]
