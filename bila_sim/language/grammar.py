"""Captions: one future-tense sentence, in English or Japanese, about what a placement will do.

The captioning models see the scene before the robot acts and must say what
will happen, so every reference caption is a prediction: English in the future
tense ("will ..."), Japanese in non-past forms with varied endings (〜でしょう,
〜だろう, 〜ます, plain, 〜はずです, ...). `describe` writes several references per
episode from its `Outcome` list; they differ in wording and structure so that a
model learns the events, not one template.

How a sentence is built
-----------------------
1. *What to say* (`_choose`). A collision episode (any ``hit`` or ``lands_on``)
   must state its primary interaction (the ``lands_on`` if there is one, else
   the target's first ``hit``, else the hand's or forearm's first ``hit``) and
   every major consequence (each ``tips_over``, ``falls_off``, ``rolls`` and
   ``knocks``). Other hits and ``pushed`` are minor: each reference keeps or
   drops each of them by chance. The choice is closed under ``cause``: stating
   an outcome states the interactions that led to it, so a chain is told from
   its beginning (the target hits A, A knocks B, B falls off).
2. *In what order* (`_clauses`). The chosen outcomes form a forest by ``cause``;
   it is read depth first, the primary interaction's tree first, a child whose
   subject is its parent's object next to its parent (so it can continue it:
   "..., which will roll away"). An interaction and the change of state of the
   obstacle it touched can become one clause ("knock over the white cup",
   "knock the apple off the desk").
3. *How to say it* (`_english`, `_japanese`). A frame for the first clause
   (plain, "When the robot places ...", passive, "Because ...", object-first
   word order in Japanese) and a joiner for each later clause chosen from its
   relation to the clause before: same subject ("... and tip over"), the
   previous object ("..., which will ...", "その結果..."), or another object
   (", and ... will ..."). Causal joiners ("so", "causing it to", ので, ため)
   are used only when the previous clause states the actual cause.
   Every verb, agent and target phrase is drawn from a list of synonyms.

Truthfulness
------------
A caption states exactly the outcomes in its ``stated`` tuple and nothing
else: each clause is generated from one outcome (or an interaction and its own
consequence) and names only that outcome's subject and object, besides the
target and the destination. A consequence is always said of its own subject.
When an obstacle type appears more than once in the scene, references avoid
"the apple": the first one named is "one of the apples" or "an apple", the
next "the other apple", later mentions "that apple" or "the first apple".
Safe episodes (no hit, no lands_on) say that the target will be placed without
touching anything, plus what becomes of the target itself. `required` gives the
outcomes every caption of an episode states, for checks downstream.
In Japanese a subject is left unsaid only where it cannot be misread: after the
clause with the same subject, and never when a different subject is the topic.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from bila_sim.errors import ConfigError, UnknownNameError
from bila_sim.facts import (
    FIRST_OBSTACLE_ID,
    FOREARM_ID,
    HAND_ID,
    STATES,
    TARGET_ID,
    Outcome,
    is_collision,
    primary_interaction,
)
from bila_sim.world.catalog import DESTINATIONS, OBJECTS

LANGS = ("en", "ja")
"""Caption languages, in the order `describe` writes them."""
MAJOR = ("tips_over", "falls_off", "rolls", "knocks")
"""Consequences every collision caption must state; the rest of the list is optional."""
OPTIONAL_P = 0.5
"""Chance that a reference states a minor outcome (another hit, a push)."""
FUSE_P = 0.4
"""Chance that an interaction and its object's change of state share one verb."""
MAX_DRAWS = 200
"""Draws per reference when it must differ from the earlier ones; the smallest
sentence has far more variants than that many draws could miss."""

_ENTRIES = {e.name: e for e in (*OBJECTS, *DESTINATIONS)}
_EN_SPECIAL = {"rubiks_cube": "Rubik's cube", "tv_remote": "TV remote",
               "two_board_shelf": "two-tier shelf", "hand": "robot's hand", "forearm": "robot's arm"}
_JA_AGENT = {"hand": "ロボットの手", "forearm": "ロボットの腕"}


@dataclass(frozen=True)
class Caption:
    """One reference sentence and the indices (into the outcome list) of what it states."""

    lang: str
    text: str
    stated: tuple[int, ...]


def display_name(name: str, lang: str) -> str:
    """How a caption names a catalogue entry (object, destination, ``"hand"``, ``"forearm"``)."""
    if lang not in LANGS:
        raise ConfigError(f"unknown caption language {lang!r}; use one of {', '.join(LANGS)}")
    if name not in _ENTRIES and name not in _JA_AGENT:
        raise UnknownNameError("object or destination", name, [*_ENTRIES, *_JA_AGENT])
    if lang == "en":
        return _EN_SPECIAL.get(name, name.replace("_", " "))
    return _JA_AGENT.get(name) or _ENTRIES[name].name_ja


# ---- word lists -----------------------------------------------------------------------------
# English verb phrases are bare (the joiners add "will"); {o} is the object, {d} the destination,
# {a} the agent of a passive. Japanese predicates are (complement, verb, conjugation class):
# "g" godan, "i" ichidan, "s" suru.

JaVerb = tuple[str, str, str]

_EN_TARGET = ("the grasped {x}", "the {x} in the robot's hand", "the {x} being placed", "the held {x}",
              "the {x} the robot is holding")
_EN_TARGET_WHEN = ("the {x}", "the grasped {x}", "the held {x}", "the {x} in its hand")
"""Target phrases that read well as the object of the robot's placing ("the robot places ...")."""
_EN_AGENT = {HAND_ID: ("the robot's hand", "the gripper", "the fingers", "the robot's fingers"),
             FOREARM_ID: ("the robot's arm", "the forearm", "the robot's forearm", "the arm")}
_EN_WHEN = ("When the robot places {t} on the {d}, ", "As the robot sets {t} down, ",
            "If the robot puts {t} down here, ", "Once the robot lowers {t} onto the {d}, ")
EN_HIT = ("hit {o}", "bump into {o}", "collide with {o}", "knock against {o}", "strike {o}",
           "run into {o}", "brush against {o}")
EN_KNOCK = ("knock into {o}", "bump into {o}", "hit {o}", "crash into {o}", "strike {o}", "collide with {o}")
EN_LAND = ("land on top of {o}", "end up on top of {o}", "come to rest on {o}", "end up resting on {o}")
EN_PASSIVE_HIT = ("be hit by {a}", "be struck by {a}", "be bumped by {a}")
EN_STATE = {"tips_over": ("fall over", "tip over", "topple", "topple over"),
             "falls_off": ("fall off the {d}", "drop off the {d}", "tumble off the {d}"),
             "rolls": ("roll away", "roll across the {d}", "start rolling", "roll along the {d}"),
             "pushed": ("slide", "slide across the {d}", "shift out of place")}
EN_STATE_CAUSED = {"tips_over": ("be knocked over",), "falls_off": ("be knocked off the {d}",),
                    "rolls": ("be sent rolling",),
                    "pushed": ("be pushed aside", "be shoved", "be pushed out of place")}
EN_FUSED = {"tips_over": ("knock over {o}", "knock {o} over", "topple {o}", "tip {o} over"),
             "falls_off": ("knock {o} off the {d}", "push {o} off the {d}", "send {o} off the {d}"),
             "rolls": ("send {o} rolling", "set {o} rolling", "make {o} roll away"),
             "pushed": ("push {o} aside", "shove {o} aside", "push {o} out of the way", "nudge {o} aside")}
EN_FUSED_PASSIVE = {"tips_over": ("be knocked over by {a}", "be toppled by {a}"),
                     "falls_off": ("be knocked off the {d} by {a}", "be pushed off the {d} by {a}"),
                     "rolls": ("be sent rolling by {a}", "be set rolling by {a}"),
                     "pushed": ("be pushed aside by {a}", "be shoved aside by {a}")}
EN_SAFE = ("{t} will be placed on the {d} without touching anything",
            "the robot will put {r} down on the {d} without hitting any of the objects",
            "{t} will go onto the {d} without bumping into anything",
            "the robot will set {r} on the {d} without colliding with anything",
            "{t} will reach the {d} without touching any of the obstacles")
"""{t}: the target as subject, {r}: as the robot's object."""
EN_SAFE_ONLY = ("the robot will place {r} on the {d} safely", "{t} will be set down on the {d} safely")
"""Safe sentences that cannot take a 'but it will tip over' afterwards."""
_EN_SAFE_THEN = (", but {s} will then {vp}", ", and then {s} will {vp}", ", but afterwards {s} will {vp}")
"""{s}: "it" after the target as subject, its name after the robot (where "it" could be the robot)."""

_JA_TARGET = ("把持している{x}", "ロボットが持っている{x}", "つかんでいる{x}", "置こうとしている{x}",
              "ロボットの手にある{x}")
_JA_TARGET_WHEN = ("{x}", "把持している{x}", "手に持っている{x}")
"""Target phrases that read well as the object of the robot's placing (no 置こうとしている)."""
_JA_AGENT_FORMS = {HAND_ID: ("ロボットの手", "グリッパー", "ロボットの指", "指先"),
                   FOREARM_ID: ("ロボットの腕", "前腕", "ロボットの前腕", "アーム")}
_JA_WHEN = ("ロボットが{t}を{d}に置くと、", "{t}を{d}の上に置くとき、",
            "ロボットが{t}を{d}に置こうとすると、")
JA_HIT: tuple[JaVerb, ...] = (("{o}に", "当たる", "g"), ("{o}に", "ぶつかる", "g"),
                               ("{o}と", "衝突する", "s"), ("{o}に", "接触する", "s"),
                               ("{o}に", "ぶつかってしまう", "g"))
JA_KNOCK: tuple[JaVerb, ...] = (("{o}に", "当たる", "g"), ("{o}に", "ぶつかる", "g"),
                                 ("{o}と", "衝突する", "s"))
JA_LAND: tuple[JaVerb, ...] = (("{o}の上に", "乗る", "g"), ("{o}の上に", "載る", "g"),
                                ("{o}の上に", "乗り上げる", "i"), ("{o}の上で", "止まる", "g"))
JA_STATE: dict[str, tuple[JaVerb, ...]] = {
    "tips_over": (("", "倒れる", "i"), ("", "転倒する", "s"), ("横倒しに", "なる", "g"),
                  ("", "ひっくり返る", "g")),
    "falls_off": (("{d}から", "落ちる", "i"), ("{d}から", "落下する", "s"), ("{d}から", "転げ落ちる", "i")),
    "rolls": (("", "転がる", "g"), ("", "転がっていく", "g"), ("{d}の上を", "転がる", "g")),
    "pushed": (("", "ずれる", "i"), ("少し", "動く", "g"), ("横に", "ずれる", "i"))}
JA_STATE_CAUSED: dict[str, tuple[JaVerb, ...]] = {
    "tips_over": (("", "倒される", "i"),), "falls_off": (("{d}から", "落とされる", "i"),),
    "rolls": (("", "転がされる", "i"),),
    "pushed": (("", "押しのけられる", "i"), ("", "押される", "i"), ("横に", "押しやられる", "i"))}
JA_FUSED: dict[str, tuple[JaVerb, ...]] = {
    "tips_over": (("{o}を", "倒す", "g"), ("{o}を", "ひっくり返す", "g"), ("{o}を", "転倒させる", "i")),
    "falls_off": (("{o}を{d}から", "落とす", "g"), ("{o}を{d}から", "突き落とす", "g")),
    "rolls": (("{o}を", "転がす", "g"), ("{o}を", "転がしてしまう", "g")),
    "pushed": (("{o}を", "押しのける", "i"), ("{o}を", "ずらす", "g"), ("{o}を横に", "押しやる", "g"))}
JA_SAFE: tuple[tuple[str, JaVerb, bool], ...] = (
    ("{t}は何にも触れずに", ("{d}の上に", "置かれる", "i"), True),
    ("{t}はどの物にもぶつからずに", ("{d}に", "置かれる", "i"), True),
    ("{t}は周りの物に当たることなく", ("{d}に", "置かれる", "i"), True),
    ("ロボットは{t}を何にも当てずに", ("{d}に", "置く", "g"), False),
    ("ロボットは{t}を障害物に接触させることなく", ("{d}の上に", "置く", "g"), False),
    ("ロボットは{t}を他の物に触れさせずに", ("{d}へ", "置く", "g"), False))
"""(opening, predicate, whether the target is the subject)."""
_JA_ENDINGS = ("{p}でしょう", "{p}だろう", "{m}", "{p}", "{p}と考えられます", "{p}はずです")
_GODAN = {"る": ("り", "って"), "う": ("い", "って"), "つ": ("ち", "って"), "く": ("き", "いて"),
          "す": ("し", "して"), "む": ("み", "んで"), "ぶ": ("び", "んで"), "ぬ": ("に", "んで"),
          "ぐ": ("ぎ", "いで")}
_EN_ORDINALS = ("first", "second", "third", "fourth", "fifth", "sixth", "seventh", "eighth", "ninth")
_JA_NUMERALS = "一二三四五六七八九"


def _pick(rng: np.random.Generator, options: Sequence):
    """One option, drawn from ``rng`` (the only source of randomness here)."""
    return options[int(rng.integers(len(options)))]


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


# ---- references to instances ----------------------------------------------------------------


class _Mentions:
    """Names instances in the order a sentence mentions them, unambiguously.

    A type that appears once in the scene is "the apple"; a duplicated type
    never gets a bare definite article, because a reader could not tell which
    apple: first "one of the apples", then "the other apple", then "that apple"
    or, with both named, "the first apple".
    """

    def __init__(self, names: dict[int, str], lang: str, rng: np.random.Generator) -> None:
        self._names, self._lang, self._rng = names, lang, rng
        self._said: list[int] = []
        self._counts = Counter(n for i, n in names.items() if i >= FIRST_OBSTACLE_ID)

    def __call__(self, i: int, first: Sequence[str] | None = None) -> str:
        """A noun phrase for instance ``i``; ``first`` overrides the target's first-mention forms."""
        if i in (HAND_ID, FOREARM_ID):
            agents = _EN_AGENT if self._lang == "en" else _JA_AGENT_FORMS
            return _pick(self._rng, agents[i])
        name = self._names[i]
        x = display_name(name, self._lang)
        same = [j for j in self._said if self._names[j] == name]
        if i == TARGET_ID:
            forms = self._target_forms(i in same, first)
        elif self._counts[name] == 1:
            forms = ("the {x}",) if self._lang == "en" else ("{x}", "その{x}") if i in same else ("{x}",)
        else:
            forms = self._duplicate_forms(i, same, self._counts[name])
        if i not in same:
            self._said.append(i)
        return _pick(self._rng, forms).format(x=x, xs=_plural(x), a=_article(x))

    def _target_forms(self, again: bool, first: Sequence[str] | None) -> Sequence[str]:
        if again:
            return ("the {x}",) if self._lang == "en" else ("{x}", "その{x}")
        if first is not None:
            return first
        return _EN_TARGET if self._lang == "en" else _JA_TARGET

    def _duplicate_forms(self, i: int, same: list[int], count: int) -> Sequence[str]:
        en = self._lang == "en"
        if i not in same:
            k = len(same)
            if k == 0:
                return ("one of the {xs}", "{a} {x}") if en else ("{x}の一つ", "一つの{x}")
            if k == 1 and count == 2:
                return ("the other {x}",) if en else ("もう一つの{x}",)
            if k == 1:
                return ("another {x}",) if en else ("別の{x}",)
            return (f"a {_EN_ORDINALS[k]} {{x}}",) if en else (f"{_JA_NUMERALS[k]}つ目の{{x}}",)
        if len(same) == 1:
            return ("that {x}", "the same {x}") if en else ("その{x}", "同じ{x}")
        k = same.index(i)
        if k == 1 and count == 2:
            return ("the other {x}",) if en else ("もう一つの{x}",)
        return (f"the {_EN_ORDINALS[k]} {{x}}",) if en else (f"{_JA_NUMERALS[k]}つ目の{{x}}",)


def _plural(x: str) -> str:
    return x + ("es" if x.endswith(("s", "x", "ch", "sh")) else "s")


def _article(x: str) -> str:
    return "an" if x[0].lower() in "aeiou" else "a"


# ---- what to say, in what order -------------------------------------------------------------


def _primary(outcomes: list[Outcome]) -> int:
    """The interaction a collision caption is about (`bila_sim.facts.primary_interaction`)."""
    found = primary_interaction(outcomes)
    if found is None:
        raise ValueError("a collision episode has a hit or a lands_on")
    return found


def _with_causes(outcomes: list[Outcome], chosen: set[int]) -> set[int]:
    """``chosen`` and every interaction that led to one of them: chains are told from the start."""
    closed, todo = set(), list(chosen)
    while todo:
        i = todo.pop()
        if i in closed or not 0 <= i < len(outcomes):
            continue
        closed.add(i)
        todo.append(outcomes[i].cause)
    return closed


def required(outcomes: list[Outcome]) -> set[int]:
    """What every caption of the episode states: the primary interaction, major consequences
    and their causes in a collision; the target's own change of state in a safe placement."""
    if not is_collision(outcomes):
        return {i for i, o in enumerate(outcomes) if o.subject == TARGET_ID and o.kind in STATES}
    majors = {i for i, o in enumerate(outcomes) if o.kind in MAJOR}
    return _with_causes(outcomes, majors | {_primary(outcomes)})


def _choose(outcomes: list[Outcome], rng: np.random.Generator) -> set[int]:
    """The required outcomes plus a random share of the minor ones (with their causes)."""
    must = required(outcomes)
    if not is_collision(outcomes):
        return must
    extra = {i for i in range(len(outcomes)) if i not in must and rng.random() < OPTIONAL_P}
    return _with_causes(outcomes, must | extra)


Clause = tuple[int, int]
"""(index of the outcome a clause states, index of its object's change of state told with the
same verb or -1)."""


def _clauses(outcomes: list[Outcome], chosen: set[int], rng: np.random.Generator) -> list[Clause]:
    """The chosen outcomes in telling order: depth first along ``cause``, primary tree first."""
    children: dict[int, list[int]] = {i: [] for i in [-1, *sorted(chosen)]}
    for i in sorted(chosen):
        children[outcomes[i].cause if outcomes[i].cause in chosen else -1].append(i)
    roots = children[-1]
    if is_collision(outcomes):
        top = _primary(outcomes)
        while outcomes[top].cause in chosen:
            top = outcomes[top].cause
        roots = [top, *(r for r in roots if r != top)]
    order: list[Clause] = []

    def visit(i: int) -> None:
        o = outcomes[i]
        kids = sorted(children[i], key=lambda j: (outcomes[j].subject != o.object,
                                                  outcomes[j].subject != o.subject, j))
        fused = -1
        if o.kind in ("hit", "knocks") and kids and outcomes[kids[0]].subject == o.object \
                and outcomes[kids[0]].kind in STATES and rng.random() < FUSE_P:
            fused = kids.pop(0)
        order.append((i, fused))
        for j in kids:
            visit(j)

    for r in roots:
        visit(r)
    return order


def _relation(prev_subject: int, prev_object: int, subject: int) -> str:
    """How a clause's subject relates to the clause before it: "same", "obj" or "other"."""
    if subject == prev_subject:
        return "same"
    return "obj" if subject == prev_object else "other"


@dataclass
class _Ctx:
    """What the realisers of one sentence share."""

    outcomes: list[Outcome]
    clauses: list[Clause]
    refs: _Mentions
    dest: str
    rng: np.random.Generator
    said_because: bool = False

    def pick(self, options: Sequence):
        return _pick(self.rng, options)

    def causal(self, k: int) -> bool:
        """Whether clause ``k`` may be joined by "so", ので...: clause ``k - 1`` states its cause
        (so the connective is true), and no other causal connective was used (two read badly)."""
        return (not self.said_because and k > 0
                and self.outcomes[self.clauses[k][0]].cause == self.clauses[k - 1][0])

    def pick_joiner(self, plain: Sequence[str], causal: Sequence[str]) -> str:
        """A joiner from ``plain`` + ``causal``, remembering whether it claimed a cause."""
        joiner = self.pick([*plain, *causal])
        self.said_because = self.said_because or joiner in causal
        return joiner

    def ends(self, k: int) -> tuple[int, int]:
        """(subject, object) of clause ``k``."""
        o = self.outcomes[self.clauses[k][0]]
        return o.subject, o.object


# ---- English --------------------------------------------------------------------------------


def _en_vp(c: _Ctx, clause: Clause, obj: str | None = None) -> str:
    """The bare verb phrase of a clause; ``obj`` replaces the object's noun phrase (a pronoun)."""
    i, fused = clause
    o = c.outcomes[i]
    if o.kind in STATES:
        forms = EN_STATE[o.kind] + (EN_STATE_CAUSED[o.kind] if o.cause >= 0 else ())
        return c.pick(forms).format(d=c.dest)
    if fused >= 0:
        template = c.pick(EN_FUSED[c.outcomes[fused].kind])
    else:
        template = c.pick({"hit": EN_HIT, "knocks": EN_KNOCK, "lands_on": EN_LAND}[o.kind])
    return template.format(o=obj or c.refs(o.object), d=c.dest)


def _en_passive(c: _Ctx) -> tuple[str, int, int]:
    """'The apple will be hit by the gripper': the head clause with its object as subject."""
    i, fused = c.clauses[0]
    o = c.outcomes[i]
    head = c.refs(o.object)
    forms = EN_FUSED_PASSIVE[c.outcomes[fused].kind] if fused >= 0 else EN_PASSIVE_HIT
    template = c.pick(forms)
    # The agent, last in the clause, is no "previous object": "..., causing it to" would read as the head.
    return f"{head} will " + template.format(a=c.refs(o.subject), d=c.dest), o.object, -1


def _en_head(c: _Ctx) -> tuple[str, int, int, int]:
    """The first clause(s) in a random frame: (text, topic, last object, clauses consumed)."""
    subject, obj = c.ends(0)
    kind = c.outcomes[c.clauses[0][0]].kind
    frames = ["plain", "plain", "when"] + (["passive"] if kind == "hit" else [])
    if len(c.clauses) > 1 and c.causal(1) and _relation(subject, obj, c.ends(1)[0]) != "same":
        frames.append("because")
        if len(c.clauses) == 2 and c.ends(1)[0] == obj and c.clauses[0][1] < 0:
            frames.append("reverse")
    frame = c.pick(frames)
    c.said_because = frame in ("because", "reverse")
    if frame == "passive":
        text, topic, last = _en_passive(c)
        return text, topic, last, 1
    if frame == "reverse":
        first = c.refs(c.ends(1)[0])
        effect = _en_vp(c, c.clauses[1])
        reason = f"{c.refs(subject)} will {_en_vp(c, c.clauses[0], obj='it')}"
        return f"{first} will {effect} {c.pick(('because', 'since'))} {reason}", -1, -1, 2
    if frame == "when":
        opening = c.pick(_EN_WHEN).format(t=c.refs(TARGET_ID, _EN_TARGET_WHEN), d=c.dest)
        who = "it" if subject == TARGET_ID else c.refs(subject)
        return f"{opening}{who} will {_en_vp(c, c.clauses[0])}", subject, obj, 1
    text = f"{c.refs(subject)} will {_en_vp(c, c.clauses[0])}"
    if frame == "because":
        s1, o1 = c.ends(1)
        second = f"{c.refs(s1)} will {_en_vp(c, c.clauses[1])}"
        return f"{c.pick(('because', 'since'))} {text}, {second}", s1, o1, 2
    return text, subject, obj, 1


def _en_join(c: _Ctx, k: int, rel: str, same_object: bool) -> str:
    """Clause ``k`` joined to the sentence so far."""
    if rel == "same":
        pronoun = "it" if same_object else None
        return c.pick((" and {vp}", " and then {vp}")).format(vp=_en_vp(c, c.clauses[k], obj=pronoun))
    plain = [", and {np} will {vp}", ", which will {vp}" if rel == "obj" else ", while {np} will {vp}"]
    causal = []
    if c.causal(k):
        causal = [", so {np} will {vp}", ", and as a result {np} will {vp}"]
        causal += [", causing {np} to {vp}"] if rel == "obj" else []
    template = c.pick_joiner(plain, causal)
    np_ = c.refs(c.ends(k)[0]) if "{np}" in template else ""
    return template.format(np=np_, vp=_en_vp(c, c.clauses[k]))


def _english(c: _Ctx) -> str:
    text, topic, last, k = _en_head(c)
    for n in range(k, len(c.clauses)):
        subject, obj = c.ends(n)
        text += _en_join(c, n, _relation(topic, last, subject), obj >= 0 and obj == last)
        topic, last = subject, obj
    return text


def _en_safe(c: _Ctx) -> str:
    """No contact; then what becomes of the target itself, if anything."""
    template = c.pick(EN_SAFE + (() if c.clauses else EN_SAFE_ONLY))
    forms = _EN_TARGET_WHEN if "{r}" in template else _EN_TARGET
    t = c.refs(TARGET_ID, forms)
    text = template.format(t=t, r=t, d=c.dest)
    if not c.clauses:
        return text
    then = c.pick(_EN_SAFE_THEN)
    s = c.refs(TARGET_ID) if "{r}" in template else "it"
    text += then.format(s=s, vp=_en_vp(c, c.clauses[0]))
    return text + "".join(f" and {_en_vp(c, clause)}" for clause in c.clauses[1:])


# ---- Japanese -------------------------------------------------------------------------------


def _ja_pred(c: _Ctx, clause: Clause) -> tuple[str, str, str]:
    """(complement with the object named, verb, class) of a clause."""
    i, fused = clause
    o = c.outcomes[i]
    if o.kind in STATES:
        forms = JA_STATE[o.kind] + (JA_STATE_CAUSED[o.kind] if o.cause >= 0 else ())
        comp, verb, cls = c.pick(forms)
        return comp.format(d=c.dest), verb, cls
    if fused >= 0:
        forms = JA_FUSED[c.outcomes[fused].kind]
    else:
        forms = {"hit": JA_HIT, "knocks": JA_KNOCK, "lands_on": JA_LAND}[o.kind]
    comp, verb, cls = c.pick(forms)
    return comp.format(o=c.refs(o.object), d=c.dest), verb, cls


def _ja_link(c: _Ctx, verb: str, cls: str, rel: str, causal: bool) -> str:
    """The previous verb in a connective form that leads into the next clause."""
    renyou, te = conjugate(verb, cls)
    plain = [te + "、", renyou + "、"] + ([te] if rel == "same" else [])
    plain += [renyou + "、また、"] if rel == "other" and not causal else []
    return c.pick_joiner(plain, [verb + "ので、", verb + "ため、", renyou + "、その結果、"] if causal else [])


def _ja_end(c: _Ctx, verb: str, cls: str) -> str:
    return c.pick(_JA_ENDINGS).format(p=verb, m=conjugate(verb, cls)[0] + "ます")


def _ja_head(c: _Ctx) -> tuple[str, str, str, bool]:
    """The first clause up to its verb in a random frame: (text, verb, class, whether its
    subject became the sentence's topic, by は or by being left unsaid)."""
    subject, _ = c.ends(0)
    frame = c.pick(("plain", "plain", "when", "object_first"))
    if frame == "when":
        opening = c.pick(_JA_WHEN).format(t=c.refs(TARGET_ID, _JA_TARGET_WHEN), d=c.dest)
        who = "" if subject == TARGET_ID and c.rng.random() < 0.5 else c.refs(subject) + "が"
        comp, verb, cls = _ja_pred(c, c.clauses[0])
        return opening + who + comp, verb, cls, not who
    if frame == "object_first" and c.clauses[0][1] < 0:
        comp, verb, cls = _ja_pred(c, c.clauses[0])
        # "りんごに置こうとしている..." would read as placing on the apple.
        return comp + c.refs(subject, _JA_TARGET[:3]) + "が", verb, cls, False
    particle = c.pick(("が", "は"))
    who = c.refs(subject) + particle
    comp, verb, cls = _ja_pred(c, c.clauses[0])
    return who + comp, verb, cls, particle == "は"


def _japanese(c: _Ctx) -> str:
    text, verb, cls, topical = _ja_head(c)
    head = topic = c.ends(0)[0]
    last = c.ends(0)[1]
    for k in range(1, len(c.clauses)):
        subject, obj = c.ends(k)
        rel = _relation(topic, last, subject)
        # A subject left unsaid is read as the topic when there is one, so say any other.
        if rel == "same" and topical and subject != head:
            rel = "other"
        text += _ja_link(c, verb, cls, rel, c.causal(k))
        who = "" if rel == "same" else c.refs(subject) + "が"
        comp, verb, cls = _ja_pred(c, c.clauses[k])
        text += who + comp
        topic, last = subject, obj
    return text + _ja_end(c, verb, cls)


def _ja_safe(c: _Ctx) -> str:
    """No contact; then what becomes of the target itself, if anything."""
    opening, (comp, verb, cls), target_subject = c.pick(JA_SAFE)
    forms = _JA_TARGET if target_subject else _JA_TARGET_WHEN
    text = opening.format(t=c.refs(TARGET_ID, forms)) + comp.format(d=c.dest)
    if not c.clauses:
        return text + _ja_end(c, verb, cls)
    renyou, te = conjugate(verb, cls)
    text += c.pick((verb + "が、", te + "、", renyou + "、")) + c.pick(("その後", "そのあと", ""))
    text += "" if target_subject and c.rng.random() < 0.5 else c.refs(TARGET_ID) + "は"
    comp, verb, cls = _ja_pred(c, c.clauses[0])
    for clause in c.clauses[1:]:
        text += comp + conjugate(verb, cls)[1]
        comp, verb, cls = _ja_pred(c, clause)
    return text + comp + _ja_end(c, verb, cls)


# ---- the public entry points ----------------------------------------------------------------


def _caption(outcomes: list[Outcome], names: dict[int, str], destination: str, lang: str,
             rng: np.random.Generator) -> Caption:
    """One reference: choose what to state, order it, realise it in ``lang``."""
    chosen = _choose(outcomes, rng)
    clauses = _clauses(outcomes, chosen, rng)
    c = _Ctx(outcomes, clauses, _Mentions(names, lang, rng), display_name(destination, lang), rng)
    if lang == "en":
        body = _english(c) if is_collision(outcomes) else _en_safe(c)
        text = body[0].upper() + body[1:] + "."
    else:
        text = (_japanese(c) if is_collision(outcomes) else _ja_safe(c)) + "。"
    stated = sorted({i for clause in clauses for i in clause if i >= 0})
    return Caption(lang, text, tuple(stated))


EXTRA_DRAWS = 20
"""Draws spent looking for a new text beyond the guaranteed three; a plain situation
(a safe placement) has few variants, so a repeat is then accepted."""


def _references(make: Callable[[], Caption], n_refs: int) -> list[Caption]:
    """``n_refs`` captions from ``make``: the first min(3, n_refs) all different, the rest
    different too unless ``EXTRA_DRAWS`` draws find no new text."""
    need, refs = min(3, n_refs), []
    for k in range(n_refs):
        for _ in range(MAX_DRAWS if k < need else EXTRA_DRAWS):
            caption = make()
            if caption.text not in {r.text for r in refs}:
                break
        else:
            if k < need:
                raise RuntimeError("the caption grammar ran out of variants; it has too few synonyms")
        refs.append(caption)
    return refs


def describe(outcomes: list[Outcome], names: dict[int, str], destination: str,
             rng: np.random.Generator, n_refs: int = 5) -> list[Caption]:
    """``n_refs`` English references, then ``n_refs`` Japanese ones, for one episode.

    ``names`` maps every instance id of the scene to its catalogue name (hand
    and forearm as ``"hand"`` and ``"forearm"``): it is how duplicated obstacle
    types are recognised. All randomness comes from ``rng``.
    """
    return [caption for lang in LANGS
            for caption in _references(lambda lang=lang: _caption(outcomes, names, destination, lang, rng),
                                       n_refs)]
