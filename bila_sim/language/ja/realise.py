"""Japanese sentences from a planned `bila_sim.language.grammar.Sentence`: non-past, varied endings.

Clauses are linked by a verb's te-form or 連用形 (neutral), 〜てから / その後
(sequence, only where the clause is later) or ので / ため / その結果 (causal, only
where the previous clause states its evidenced cause); a subject is dropped
where it is the previous one, and the sentence ends in one of the lexicon's
endings (short ones mostly). A safe sentence says the target is placed, maybe
that an obstacle stays untouched, then what becomes of the target. Every word
comes from `bila_sim.language.ja.lexicon`.

Bands (`bila_sim.language.bands`). A Japanese hedge scopes over the clauses
chained to it, so the clauses go in *runs* of one band. A hedged run may open
with a band adverb (おそらく, もしかすると: `lexicon.BAND_ADVERBS`), and must
where a certain run comes before it (else the hedge would reach back over it);
it ends in an ending of its band (かもしれません; おそらく…でしょう) or, when
another run follows, a closing link that says its band (〜可能性が高く、,
〜かもしれず、: `lexicon.CLOSURES`). A certain run has neither: "will" is the
unmarked prediction (でしょう, はずです).
"""

from __future__ import annotations

from bila_sim.facts import STATES, TARGET_ID
from bila_sim.language.bands import CERTAIN, HEDGED, LIKELY
from bila_sim.language.fact_strings import locator_fact
from bila_sim.language.grammar import LONG_GAP, Refs, Sentence, say
from bila_sim.language.ja import lexicon
from bila_sim.world.catalog import get_destination

SHORT_ENDING_P = 0.85
"""Chance that a sentence ends in one of the short endings (でしょう, はずです, ...)."""
ADVERB_P = 0.6
"""Chance that a hedged run says its band adverb where it need not (its ending or closing link says it)."""
ADVERB_AFTER_SUBJECT_P = 0.4
"""Chance that a band adverb comes after the clause's subject (ペットボトルはおそらく…) rather than before it."""
FRAMES = (("plain", 5), ("when", 4), ("opener", 1))
"""The first clause's frames and their weights: plain (Xが / Xは ...), an opening about the placing
(ロボットが…置くと、…), a fronted adverbial (今回、…)."""
TARGET_SPREAD = 8
"""The target's first mention draws its phrase from the lexicon's list started at one of its first
`TARGET_SPREAD` entries, so that no one participle (持ち上げた) opens most sentences."""
_GODAN = {"る": ("り", "って"), "う": ("い", "って"), "つ": ("ち", "って"), "く": ("き", "いて"),
          "す": ("し", "して"), "む": ("み", "んで"), "ぶ": ("び", "んで"), "ぬ": ("に", "んで"),
          "ぐ": ("ぎ", "いで")}


def conjugate(verb: str, cls: str) -> tuple[str, str]:
    """(連用形, て形) of a verb, enough for the joiners and the ます ending."""
    if cls == "s":
        return verb[:-2] + "し", verb[:-2] + "して"
    if cls == "i":
        return verb[:-1], verb[:-1] + "て"
    if verb.endswith("いく"):  # 行く is the one irregular godan verb: 行って
        return verb[:-1] + "き", verb[:-1] + "って"
    renyou, te = _GODAN[verb[-1]]
    return verb[:-1] + renyou, verb[:-1] + te


def obstacle(refs: Refs, i: int, x: str, first: str, again: bool) -> str:
    """The noun phrase of obstacle ``i`` (``x`` its display name, ``first`` with the attributes of a
    first mention): locators and order words come before the name (左側の赤いコップ)."""
    name, code = refs.things[i].name, refs.codes[i]
    if again and refs.last.get(name) == i and refs.rng.random() < 0.5:
        return f"その{x}"
    if again and refs.counts[name] == 1:  # its locator only added detail: said once is enough
        return x
    if code is None:
        return first
    refs.facts.add(locator_fact(name, code))
    if code in lexicon.ORDINAL:
        if not again and code == "first" and refs.counts[name] == 2:
            return lexicon.FIRST_OF_TWO.format(x=first)
        return lexicon.ORDINAL[code][1 if again else 0].format(x=first)
    rel, _, other = code.partition(":")
    b, _, c = other.partition("+")  # between:B+C names two
    phrase = say(refs.rng, lexicon.LOCATOR[rel]).format(b=lexicon.display_name(b) if b else "",
                                                         c=lexicon.display_name(c) if c else "",
                                                         d=lexicon.display_name(refs.destination))
    return phrase + first


def sentence(c: Sentence) -> str:
    """The whole sentence: the collision's clauses, the safe placement or the bare placement, each run
    of clauses with its band, with its 。."""
    if c.placing:
        return _place(c) + "。"
    return (_collision(c) if c.collision else _safe(c, c.untouched)) + "。"


def target_forms(c: Sentence, forms: tuple[str, ...] = lexicon.TARGET) -> tuple[str, ...]:
    """The target's first-mention phrases, started at one of the first `TARGET_SPREAD` (see there)."""
    j = int(c.rng.integers(min(TARGET_SPREAD, len(forms))))
    return forms[j:] + forms[:j]


def _np(c: Sentence, i: int) -> str:
    return c.refs(i, target_forms(c)) if i == TARGET_ID else c.refs(i)


def _pred(c: Sentence, k: int) -> tuple[str, str, str]:
    """(complement with the object named and the degree, verb, class) of clause ``k``."""
    i, fused = c.clauses[k]
    o = c.outcomes[i]
    d = lexicon.display_name(c.dest)
    if o.kind in STATES:
        forms: tuple[lexicon.Verb, ...] = lexicon.STATE[o.kind] + (lexicon.STATE_CAUSED[o.kind] if o.evidenced else ())
        comp, verb, cls = c.say(forms)
        return comp.format(d=d), verb, cls
    strength = c.degree(k)
    obj = c.refs(o.object)  # named before the degree fact, which uses its name
    adverb = ""
    if fused >= 0:
        forms = lexicon.FUSED[c.outcomes[fused].kind]
    elif o.kind == "lands_on":
        forms = lexicon.LAND
    elif strength is not None and c.rng.random() < 0.5:
        forms = lexicon.HIT_HARD if strength == "hard" else lexicon.HIT_LIGHT
    else:
        forms = lexicon.HIT
        if strength is not None:
            adverb = c.say(lexicon.HARD if strength == "hard" else lexicon.LIGHT)
    if fused >= 0 and strength is not None:
        adverb = c.say(lexicon.HARD if strength == "hard" else lexicon.LIGHT_FUSED)
    if strength is not None:
        c.degree_fact(k, strength)
    comp, verb, cls = c.say(forms)
    return comp.format(o=obj, d=d) + adverb, verb, cls


class _Runs:
    """The bands of a sentence's units (its clauses; a safe sentence's placement first) and the
    hedge words that mark the runs of one band."""

    def __init__(self, c: Sentence, bands: list[str]) -> None:
        self.c, self.bands = c, bands
        self.adverb = False
        """Whether the run being written said its band adverb."""

    def adverb_for(self, u: int) -> str:
        """The band adverb unit ``u`` opens with ('' for none): said where a hedged run follows a
        certain one, else now and then at a hedged run's start."""
        band = self.bands[u]
        if u > 0 and band == self.bands[u - 1]:
            return ""
        self.adverb = band in HEDGED and ((u > 0 and self.bands[u - 1] == CERTAIN) or self.c.rng.random() < ADVERB_P)
        return self.c.say(lexicon.BAND_ADVERBS[band]) if self.adverb else ""

    def closes(self, u: int) -> bool:
        """Whether unit ``u`` ends a hedged run that another run follows (a closing link then)."""
        return u + 1 < len(self.bands) and self.bands[u] in HEDGED and self.bands[u + 1] != self.bands[u]

    def _fits(self, words: str, band: str, harm: bool) -> bool:
        """Whether an ending or closure of ``band`` fits the run: no risk (おそれ) of a placement
        without contact; after a likely adverb only those that go with it (`lexicon.AFTER_ADVERB`)."""
        return ((harm or words not in lexicon.HARM_ONLY)
                and not (self.adverb and band == LIKELY and words not in lexicon.AFTER_ADVERB))

    def closure(self, u: int, verb: str, harm: bool = True) -> str:
        """The link that closes unit ``u``'s run on ``verb``, saying its band (`closes`)."""
        links = [t for t in lexicon.CLOSURES[self.bands[u]] if self._fits(t, self.bands[u], harm)]
        return self.c.pick(links).format(v=verb)

    def end(self, verb: str, cls: str, harm: bool = True) -> str:
        """The sentence's ending on its last verb, in the last run's band: a likely run that said
        おそらく may end in a conjecture (でしょう)."""
        band = self.bands[-1]
        table = lexicon.SHORT_ENDINGS if self.c.rng.random() < SHORT_ENDING_P else lexicon.LONG_ENDINGS
        endings = [e for e in table[band] if self._fits(e, band, harm)]
        if band == LIKELY and self.adverb:
            endings += [e for e in lexicon.CONJECTURE_ENDINGS if e in table[CERTAIN]]
        renyou = conjugate(verb, cls)[0]
        return self.c.say(endings).format(p=verb, r=renyou, m=renyou + "ます")


def _with_adverb(runs: _Runs, u: int, who: str, comp: str, first: bool = False) -> str:
    """A clause (its subject phrase ``who`` and predicate ``comp``) with unit ``u``'s band adverb,
    before the subject or after it; at the start of the sentence maybe with a comma."""
    adverb = runs.adverb_for(u)
    if not adverb:
        return who + comp
    if who and runs.c.rng.random() < ADVERB_AFTER_SUBJECT_P:
        return who + adverb + comp
    return adverb + ("、" if first and runs.c.rng.random() < 0.5 else "") + who + comp


def _link(c: Sentence, k: int, verb: str, cls: str) -> tuple[str, str | None]:
    """The previous verb in a connective form leading into clause ``k``, and what the link claims
    (``"then"``, ``"so"`` or None: `Sentence.order_fact`)."""
    renyou, te = conjugate(verb, cls)
    options: list[tuple[str, str | None]] = [(t, None) for t in lexicon.NEUTRAL_LINKS]
    if c.later(k):
        options += [(t, "then") for t in lexicon.SEQUENCE_LINKS]
        if c.gap(k) >= LONG_GAP:
            options += [(t, "then") for t in lexicon.LONG_LINKS]
    if c.causal(k):
        options += [(t, "so") for t in lexicon.CAUSAL_LINKS]
    # さらに…さらに reads as a list: a connective word once a sentence, whatever verb form leads to it.
    said = {t.partition("、")[2] for t, _ in c.joiners} - {""}
    template, word = c.pick_joiner([o for o in options if o[0].partition("、")[2] not in said] or options)
    return template.format(te=te, r=renyou, v=verb), word


def _collision(c: Sentence) -> str:
    o = c.outcome(0)
    runs = _Runs(c, c.bands)
    frame = c.pick([f for f, w in FRAMES for _ in range(w)])
    approach = get_destination(c.dest).approach
    text = ""
    if frame == "when":
        text = c.pick(lexicon.WHEN[approach]).format(t=c.refs(TARGET_ID, target_forms(c, lexicon.TARGET_OBJ)),
                                                     p=c.place())
        text += "、"
        # The opening's subject is the robot's (or the target's): the clause says its own.
        who = c.refs(o.subject) + "が"
        topic = -1
    else:
        if frame == "opener":
            text = c.pick(lexicon.OPENERS)
        particle = c.pick(("が", "は"))
        who = _np(c, o.subject) + particle
        topic = o.subject if particle == "は" else -1
    comp, verb, cls = _pred(c, 0)
    c.state(0)
    text += _with_adverb(runs, 0, who, comp, first=frame == "plain")
    subject = o.subject
    for k in range(1, len(c.clauses)):
        ok = c.outcome(k)
        closed = runs.closes(k - 1)
        link, word = (runs.closure(k - 1, verb), None) if closed else _link(c, k, verb, cls)
        text += link
        # A subject left unsaid is read as the previous one; a は-topic stays the topic.
        # After a fused clause (its object fell too), a new clause about the subject names it
        # again ("AがBを倒し、Aが転がり"): dropped, it could be read as either. After a
        # closing link (a new run) it is said again too.
        drop = (ok.subject == subject and (topic < 0 or topic == subject) and c.clauses[k - 1][1] < 0
                and not closed)
        who = "" if drop else c.refs(ok.subject) + "が"
        comp, verb, cls = _pred(c, k)
        c.state(k)
        if word is not None:
            c.order_fact(k, word)
        text += _with_adverb(runs, k, who, comp)
        subject = ok.subject
    return text + runs.end(verb, cls)


def _safe(c: Sentence, untouched: list[int]) -> str:
    """No contact; maybe an obstacle left untouched; then what becomes of the target itself. The
    placement is the first unit of the runs, with the safe band."""
    runs = _Runs(c, [c.safe_band, *c.bands])
    approach = get_destination(c.dest).approach
    target = c.refs.canon(TARGET_ID)
    adverb = runs.adverb_for(0)
    text = adverb + ("、" if adverb and c.rng.random() < 0.5 else "")
    if untouched and c.rng.random() < 0.5:
        opening, (comp, verb, cls) = c.say(lexicon.CLEAR)
        j = c.pick(untouched)
        t = c.refs(TARGET_ID, lexicon.TARGET if opening.startswith("{t}") else lexicon.TARGET_OBJ)
        text += opening.format(t=t, o=c.refs(j))
        c.claim(f"clear({target},{c.refs.canon(j)})", c.safe_band)
    else:
        opening, (comp, verb, cls) = c.say(lexicon.SAFE[approach])
        t = c.refs(TARGET_ID, target_forms(c) if opening.startswith("{t}") else lexicon.TARGET_OBJ)
        text += opening.format(t=t)
    c.claim(f"safe({target})", c.safe_band)
    text += comp.format(p=c.place())
    if not c.clauses:
        return text + runs.end(verb, cls, harm=False)
    renyou, te = conjugate(verb, cls)
    if runs.closes(0):
        text += runs.closure(0, verb, harm=False)
    elif c.safe_band == CERTAIN and c.rng.random() < 0.3:  # "placed, but ...": a hedge would end at が
        text += verb + "が、"
    else:
        text += c.pick((te + "、", renyou + "、その後、"))
    for k in range(len(c.clauses)):
        if k:
            text += runs.closure(k, verb) if runs.closes(k) else conjugate(verb, cls)[1] + "、"
        comp, verb, cls = _pred(c, k)
        c.state(k)
        text += _with_adverb(runs, k + 1, c.refs(TARGET_ID) + "は" if k == 0 else "", comp)
    return text + runs.end(verb, cls)


def _place(c: Sentence) -> str:
    """Only that the target is placed (every outcome too unlikely to say): certain."""
    opening, (comp, verb, cls) = c.say(lexicon.PLACE[get_destination(c.dest).approach])
    t = c.refs(TARGET_ID, target_forms(c) if opening.startswith("{t}") else lexicon.TARGET_OBJ)
    return opening.format(t=t) + comp.format(p=c.place()) + _Runs(c, [CERTAIN]).end(verb, cls)
