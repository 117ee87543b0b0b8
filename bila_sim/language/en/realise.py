"""English sentences from a planned `bila_sim.language.grammar.Sentence`: future tense, "will ...".

The first clause gets a frame (plain, "When the robot lowers ...", or a
passive "the cup will be knocked over by ..."), the rest are joined by "and",
a sequence word ("then", "after which") only where the clause is later, a
causal one ("so", "causing it to") only where the previous clause states its
evidenced cause, or "which will" about the previous object. A safe sentence
says the target is placed, maybe that an obstacle stays untouched, then what
becomes of the target. Every word comes from `bila_sim.language.en.lexicon`.

Each clause says its band by its modal (`lexicon.MODAL`: "will", "will
probably", "might"), or, when every clause has one hedged band, a hedge before
the sentence says it ("Chances are ...", `lexicon.SENTENCE_HEDGE`) and each
clause "will". A joiner that leaves out the modal ("and then fall", "causing it
to fall") shares the previous clause's, so it joins only clauses of one band.
"""

from __future__ import annotations

from bila_sim.facts import STATES, TARGET_ID, Outcome
from bila_sim.language.bands import HEDGED
from bila_sim.language.en import lexicon
from bila_sim.language.fact_strings import locator_fact
from bila_sim.language.grammar import LONG_GAP, Refs, Sentence, say
from bila_sim.world.catalog import get_destination

TAIL_P = 0.08
"""Chance that a plain sentence about the target says how it is placed ("as the robot lowers it")."""
FRAMES = (("plain", 5), ("when", 4), ("opener", 2), ("front", 3), ("passive", 2))
"""The first clause's frames and their weights: plain ("X will ..."), an opening about the placing
("When the robot places ..."), a fronted adverbial ("This time, ..."), one about the target ("On its
way down to the desk, ...", only when the target is the subject) and a passive (of a hit)."""
TARGET_SPREAD = 8
"""The target's first mention draws its phrase from the lexicon's list started at one of its first
`TARGET_SPREAD` entries, so that no one participle ("the grasped") opens most sentences."""
SENTENCE_HEDGE_P = 0.3
"""Chance that a sentence whose clauses all have one hedged band says it once, before the sentence."""


def plural(x: str) -> str:
    """English plural of a display name (the last word)."""
    return x + ("es" if x.endswith(("s", "x", "ch", "sh")) else "s")


def obstacle(refs: Refs, i: int, x: str, first: str, again: bool) -> str:
    """The noun phrase of obstacle ``i`` (``x`` its display name, ``first`` with the attributes of a
    first mention): "the cup", "that cup", "the red cup on the left", "one of the two cups"."""
    name, code = refs.things[i].name, refs.codes[i]
    if again and refs.last.get(name) == i and refs.rng.random() < 0.5:
        return f"that {x}"
    if again and refs.counts[name] == 1:  # its locator only added detail: said once is enough
        return "the " + x
    if code is None:
        return "the " + first
    refs.facts.add(locator_fact(name, code))
    if code in lexicon.ORDINAL:
        if not again and code == "first" and refs.counts[name] == 2:
            form = lexicon.FIRST_OF_TWO
        else:
            form = lexicon.ORDINAL[code][1 if again else 0]
        return form.format(x=first, xs=plural(first))
    rel, _, other = code.partition(":")
    if rel in lexicon.TWO and refs.counts[name] == 2 and refs.rng.random() < 0.4:
        return lexicon.TWO[rel].format(xs=plural(first))
    b, _, c = other.partition("+")  # between:B+C names two
    phrase = say(refs.rng, lexicon.LOCATOR[rel]).format(b=lexicon.display_name(b) if b else "",
                                                         c=lexicon.display_name(c) if c else "",
                                                         d=lexicon.display_name(refs.destination))
    return f"the {first}{phrase}"


def sentence(c: Sentence) -> str:
    """The whole sentence: the collision's clauses, the safe placement or the bare placement, each
    clause with its band's modal or the sentence with one hedge, capitalised."""
    if c.placing:
        return _capital(_place(c))
    bands = set(c.bands) | (set() if c.collision else {c.safe_band})
    hedge = ""
    if len(bands) == 1 and bands <= set(HEDGED) and c.rng.random() < SENTENCE_HEDGE_P:
        c.whole = True
        hedge = c.say(lexicon.SENTENCE_HEDGE[bands.pop()])
    body = _collision(c) if c.collision else _safe(c, c.untouched)
    return _capital(hedge + body[0].lower() + body[1:] if hedge else body)


def _capital(body: str) -> str:
    return body[0].upper() + body[1:] + "."


def _modal(c: Sentence, band: str, table: dict[str, tuple[str, ...]] = lexicon.MODAL) -> str:
    """What a clause of ``band`` says before its verb phrase ("will" under a sentence hedge)."""
    return "will" if c.whole else c.say(table[band])


def _with_modal(template: str, modal: str) -> str:
    """A template's first " will " as ``modal``."""
    return template.replace(" will ", f" {modal} ", 1)


def _vp(c: Sentence, k: int, obj: str | None = None) -> str:
    """The bare verb phrase of clause ``k`` with its degree; ``obj`` replaces the object's phrase."""
    i, fused = c.clauses[k]
    o = c.outcomes[i]
    d = lexicon.display_name(c.dest)
    if o.kind in STATES:
        return c.say(_state_forms(o)).format(d=d)
    strength = c.degree(k)
    obj = obj or c.refs(o.object)  # named before the degree fact, which uses its name
    if fused >= 0:
        template = c.say(lexicon.FUSED[c.outcomes[fused].kind])
    elif o.kind == "lands_on":
        template = c.say(lexicon.LAND)
    elif strength is not None and c.rng.random() < 0.5:  # a verb that says the degree itself
        c.degree_fact(k, strength)
        template = c.say(lexicon.HIT_HARD if strength == "hard" else lexicon.HIT_LIGHT)
        return template.format(o=obj, d=d)
    else:
        template = c.say(lexicon.HIT)
    vp = template.format(o=obj, d=d)
    if strength is not None:
        c.degree_fact(k, strength)
        pre, post = ((lexicon.HARD_PRE, lexicon.HARD_POST) if strength == "hard"
                     else (lexicon.LIGHT_PRE, lexicon.LIGHT_POST))
        # After a fused verb ("cause the apple to roll") a degree word would tell how it rolled.
        vp = f"{c.say(pre)} {vp}" if fused >= 0 or c.rng.random() < 0.5 else vp + c.say(post)
    return vp


def _state_forms(o: Outcome) -> tuple[str, ...]:
    """English verb phrases for a change of state; the agentless passives only when evidenced."""
    return lexicon.STATE[o.kind] + (lexicon.STATE_CAUSED[o.kind] if o.evidenced else ())


def target_forms(c: Sentence, forms: tuple[str, ...] = lexicon.TARGET) -> tuple[str, ...]:
    """The target's first-mention phrases, started at one of the first `TARGET_SPREAD` (see there)."""
    j = int(c.rng.integers(min(TARGET_SPREAD, len(forms))))
    return forms[j:] + forms[:j]


def _np(c: Sentence, i: int) -> str:
    """The noun phrase of instance ``i`` as a clause's subject."""
    return c.refs(i, target_forms(c)) if i == TARGET_ID else c.refs(i)


def _head(c: Sentence) -> tuple[str, int, int, bool]:
    """The first clause in a random frame: (text, grammatical subject, last object, whether a
    "which" / object pronoun may follow)."""
    o = c.outcome(0)
    i, fused = c.clauses[0]
    # After a sentence hedge ("Chances are ...") a fronted adverbial reads as a second opening.
    frames = [f for f, w in FRAMES for _ in range(w)
              if (f != "passive" or o.kind == "hit") and (f != "front" or o.subject == TARGET_ID)
              and not (c.whole and f in ("front", "opener"))]
    frame = c.pick(frames)
    approach = get_destination(c.dest).approach
    modal = _modal(c, c.bands[0])
    if frame == "passive":
        head = c.refs(o.object)
        forms = lexicon.FUSED_PASSIVE[c.outcomes[fused].kind] if fused >= 0 else lexicon.PASSIVE_HIT
        text = f"{head} {modal} " + c.say(forms).format(a=c.refs(o.subject), d=lexicon.display_name(c.dest))
        c.state(0)
        return text, o.object, -1, False
    if frame == "when":
        opening = c.pick(lexicon.WHEN[approach]).format(t=c.refs(TARGET_ID, target_forms(c, lexicon.TARGET_OBJ)),
                                                        p=c.place())
        who = "it" if o.subject == TARGET_ID else c.refs(o.subject)
        text = f"{opening}, {who} {modal} {_vp(c, 0)}"
        c.state(0)
        return text, o.subject, o.object, True
    opening = ""
    if frame == "front":
        opening = c.pick(lexicon.FRONT[approach]).format(p=c.place())
    elif frame == "opener":
        opening = c.pick(lexicon.OPENERS)
    text = f"{opening}{_np(c, o.subject)} {modal} {_vp(c, 0)}"
    c.state(0)
    # A tail ("as the robot lowers it onto the desk") before " and VP" would take that verb too.
    if o.subject == TARGET_ID and frame != "front" and len(c.clauses) == 1 and c.rng.random() < TAIL_P:
        text += c.say(lexicon.TAIL[approach]).format(p=c.place())
        return text, o.subject, o.object, False
    return text, o.subject, o.object, True


def _join(c: Sentence, k: int, subject: int, last: int, which_ok: bool) -> tuple[str, bool]:
    """Clause ``k`` joined to the sentence so far; returns the text and whether "which" may follow.
    A sequence joiner states a ``then`` fact, a causal one a ``so`` fact (`Sentence.order_fact`);
    a joiner without a modal of its own ("and then", "causing it to") only between clauses of one band."""
    o = c.outcome(k)
    later, causal = c.later(k) and not c.then_said, c.causal(k)
    long_gap = later and c.gap(k) >= LONG_GAP
    same_band = c.bands[k] == c.bands[k - 1]
    # "X will knock Y over and fall" leaves open who falls: a change of state after a
    # fused clause (whose object changed state) is said of its subject by name.
    # One bare " and " a sentence: "X will hit Y and fall and hit Z" reads as a list.
    if (o.subject == subject and not c.and_said and same_band
            and not (o.kind in STATES and c.clauses[k - 1][1] >= 0)):
        c.and_said = True
        pronoun = "it" if which_ok and o.object >= 0 and o.object == last else None
        classes = [(lexicon.SAME_NEUTRAL, None)]
        if later:
            # After a long gap "after a while" is what a person says first.
            classes.append(((lexicon.SAME_LONG if long_gap else ()) + lexicon.SAME_SEQUENCE, "then"))
        if causal:
            classes.append((lexicon.SAME_CAUSAL, "so"))
        joiners, word = c.pick(classes)
        joiner = c.say(joiners)
        vp = _vp(c, k, obj=pronoun)
        c.state(k)
        _order(c, k, word)
        return joiner + vp, which_ok
    options: list[tuple[str, str | None]] = [(t, None) for t in lexicon.NEUTRAL_JOINERS]
    if later:
        options += [(t, "then") for t in lexicon.SEQUENCE_JOINERS + (lexicon.LONG_JOINERS if long_gap else ())]
    if o.subject == last and which_ok:
        options += [(", which will {vp}", None)] + ([(", which will then {vp}", "then")] if later else [])
    if causal:
        options += [(t, "so") for t in lexicon.CAUSAL_JOINERS if " will " in t or same_band]
        if o.subject == last and which_ok and same_band:
            options += [(", causing it to {vp}", "so")]
    template, word = c.pick_joiner(options)
    np_ = c.refs(o.subject) if "{np}" in template else ""
    text = _with_modal(template, _modal(c, c.bands[k])).format(np=np_, vp=_vp(c, k))
    c.state(k)
    _order(c, k, word)
    return text, True


def _order(c: Sentence, k: int, word: str | None) -> None:
    """Record the order fact of the joiner before clause ``k`` (one sequence word a sentence)."""
    if word is not None:
        c.order_fact(k, word)
    c.then_said |= word == "then"


def _collision(c: Sentence) -> str:
    text, subject, last, which_ok = _head(c)
    for k in range(1, len(c.clauses)):
        joined, which_ok = _join(c, k, subject, last, which_ok)
        text += joined
        subject, last = c.outcome(k).subject, c.outcome(k).object
    return text


def _safe(c: Sentence, untouched: list[int]) -> str:
    """No contact; maybe an obstacle left untouched (as likely: the grammar's ``untouched``); then
    what becomes of the target itself, each with its band."""
    approach = get_destination(c.dest).approach
    templates = lexicon.SAFE[approach]
    modal = _modal(c, c.safe_band, lexicon.SAFE_MODAL)
    if modal != "will":  # "nothing might be touched" says something else
        templates = tuple(t for t in templates if not t.startswith("nothing will"))
    template = c.say(templates)
    # "{t} will be placed ..." with "the bottle being placed" would say it twice: plain forms there.
    forms = lexicon.TARGET_OBJ if "{r}" in template or "{t} will be" in template else target_forms(c)
    t = c.refs(TARGET_ID, forms)
    text = _with_modal(template, modal).format(t=t, r=t, p=c.place())
    c.claim(f"safe({c.refs.canon(TARGET_ID)})", c.safe_band)
    clear = [p for p in lexicon.CLEAR if not _repeats(p, template)]
    if untouched and clear and c.rng.random() < 0.5:
        j = c.pick(untouched)
        text += "," + c.say(clear).format(o=c.refs(j))
        c.claim(f"clear({c.refs.canon(TARGET_ID)},{c.refs.canon(j)})", c.safe_band)
    for k in range(len(c.clauses)):
        vp = _vp(c, k)
        if k == 0:
            s = c.refs(TARGET_ID) if "{r}" in template else "it"
            joiners = [t for t in lexicon.SAFE_THEN if " will " in t or c.bands[0] == c.safe_band]
            text += _with_modal(c.say(joiners), _modal(c, c.bands[0])).format(s=s, vp=vp)
        elif c.bands[k] == c.bands[k - 1]:
            text += f" and {vp}"
        else:
            text += f", and it {_modal(c, c.bands[k])} {vp}"
        c.state(k)
    return text


def _place(c: Sentence) -> str:
    """Only that the target is placed (every outcome too unlikely to say): certain, so "will"."""
    template = c.say(lexicon.PLACE[get_destination(c.dest).approach])
    forms = lexicon.TARGET_OBJ if "{r}" in template or "{t} will be" in template else target_forms(c)
    t = c.refs(TARGET_ID, forms)
    return template.format(t=t, r=t, p=c.place())


def _repeats(phrase: str, template: str) -> bool:
    """Whether a clear phrase repeats a word of the safe template ("without touching anything,
    without touching the cup"): its "without", or any of its longer words."""
    words = {w for w in phrase.split() if w == "without" or len(w) > 4} - {"{o}"}
    return any(w in template.split() for w in words)
