"""Japanese sentences from a planned `bila_sim.language.grammar.Sentence`: non-past, varied endings.

Clauses are linked by a verb's te-form or 連用形 (neutral), 〜てから / その後
(sequence, only where the clause is later) or ので / ため / その結果 (causal, only
where the previous clause states its evidenced cause); a subject is dropped
where it is the previous one, and the sentence ends in one of the lexicon's
endings (short ones mostly). A safe sentence says the target is placed, maybe
that an obstacle stays untouched, then what becomes of the target. Every word
comes from `bila_sim.language.ja.lexicon`.
"""

from __future__ import annotations

from bila_sim.facts import STATES, TARGET_ID
from bila_sim.language.fact_strings import locator_fact
from bila_sim.language.grammar import HEDGE_P, LONG_GAP, Refs, Sentence, say
from bila_sim.language.ja import lexicon
from bila_sim.world.catalog import get_destination

SHORT_ENDING_P = 0.85
"""Chance that a sentence ends in one of the short endings (でしょう, はずです, ...)."""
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
    """The whole sentence: the collision's clauses or the safe placement, maybe hedged, with its 。."""
    body, ending = _collision(c) if c.collision else _safe(c, c.untouched)
    if c.rng.random() < HEDGE_P and ending not in lexicon.CERTAIN_ENDINGS:
        # A hedge never with an ending that claims certainty, nor a certain hedge with a doubtful one.
        hedges = lexicon.HEDGE
        if ending in lexicon.UNCERTAIN_ENDINGS:
            hedges = tuple(h for h in hedges if h not in lexicon.CERTAIN_HEDGES)
        body = c.say(hedges) + body
    return body + "。"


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
    template, word = c.pick_joiner(options)
    return template.format(te=te, r=renyou, v=verb), word


def _end(c: Sentence, verb: str, cls: str) -> tuple[str, str]:
    """The sentence's ending on its last verb, and the ending's template."""
    endings = lexicon.SHORT_ENDINGS if c.rng.random() < SHORT_ENDING_P else lexicon.LONG_ENDINGS
    ending = c.say(endings)
    return ending.format(p=verb, m=conjugate(verb, cls)[0] + "ます"), ending


def _collision(c: Sentence) -> tuple[str, str]:
    o = c.outcome(0)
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
    text += who + comp
    subject = o.subject
    for k in range(1, len(c.clauses)):
        ok = c.outcome(k)
        link, word = _link(c, k, verb, cls)
        text += link
        # A subject left unsaid is read as the previous one; a は-topic stays the topic.
        # After a fused clause (its object fell too), a new clause about the subject names it
        # again ("AがBを倒し、Aが転がり"): dropped, it could be read as either.
        drop = ok.subject == subject and (topic < 0 or topic == subject) and c.clauses[k - 1][1] < 0
        who = "" if drop else c.refs(ok.subject) + "が"
        comp, verb, cls = _pred(c, k)
        c.state(k)
        if word is not None:
            c.order_fact(k, word)
        text += who + comp
        subject = ok.subject
    ending, template = _end(c, verb, cls)
    return text + ending, template


def _safe(c: Sentence, untouched: list[int]) -> str:
    """No contact; maybe an obstacle left untouched; then what becomes of the target itself."""
    approach = get_destination(c.dest).approach
    target = c.refs.canon(TARGET_ID)
    if untouched and c.rng.random() < 0.5:
        opening, (comp, verb, cls) = c.say(lexicon.CLEAR)
        j = c.pick(untouched)
        t = c.refs(TARGET_ID, lexicon.TARGET if opening.startswith("{t}") else lexicon.TARGET_OBJ)
        text = opening.format(t=t, o=c.refs(j))
        c.facts.add(f"clear({target},{c.refs.canon(j)})")
    else:
        opening, (comp, verb, cls) = c.say(lexicon.SAFE[approach])
        t = c.refs(TARGET_ID, target_forms(c) if opening.startswith("{t}") else lexicon.TARGET_OBJ)
        text = opening.format(t=t)
    c.facts.add(f"safe({target})")
    text += comp.format(p=c.place())
    if c.clauses:
        renyou, te = conjugate(verb, cls)
        text += verb + "が、" if c.rng.random() < 0.3 else c.pick((te + "、", renyou + "、その後、"))
        verb = ""
        text += c.refs(TARGET_ID) + "は"
        for k in range(len(c.clauses)):
            if k:
                text += conjugate(verb, cls)[1] + "、"
            comp, verb, cls = _pred(c, k)
            c.state(k)
            text += comp
    ending, template = _end(c, verb, cls)
    return text + ending, template
