"""Count the sentence frames of a generated dataset's captions and check the variety targets.

    python tools/caption_frames.py DATASET_DIR [--lang en|ja] [--top N]

A *frame* is a caption's construction with its content abstracted away:

* every object noun phrase (display name, attribute words, locator phrase,
  determiner or target participle such as "the grasped", 持ち上げた, その),
  every robot part ("the gripper", ロボットの手) and every place (the
  destination, with its board) becomes ``NP``;
* every verb phrase of the lexicon's verb tables (``HIT``, ``HIT_HARD``,
  ``HIT_LIGHT``, ``LAND``, ``PASSIVE_HIT``, ``STATE``, ``STATE_CAUSED``,
  ``FUSED``, ``FUSED_PASSIVE``; in Japanese the predicate in any of its
  conjugated forms) becomes ``VP``;
* degree words ("hard", "lightly", 強く, 軽く) and the sentence's hedge
  ("Probably", たぶん) are dropped;
* everything else is kept: openings ("when the robot places NP on the NP"),
  joiners ("and then", ", after which", 〜てから, その結果), pronouns, safe
  templates, tails and endings (でしょう, はずです).

So two captions share a frame exactly when they are the same construction with
other objects, verbs or degree words in it. The targets, per language: at
least `MIN_FRAMES` distinct frames, and no frame over `MAX_SHARE` of the
captions. The table (frame, count, share) is printed most common first; the
exit status is 1 when a target is missed.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections import Counter
from collections.abc import Iterable
from functools import cache
from pathlib import Path

MIN_FRAMES = 15
"""Distinct frames a language's captions must have."""
MAX_SHARE = 0.15
"""Largest share of a language's captions any one frame may have."""


@cache
def _en_tables() -> tuple[re.Pattern[str], re.Pattern[str], list[str]]:
    from bila_sim.facts import STATES
    from bila_sim.language.en import lexicon
    from bila_sim.language.en import parse as en_parse
    from bila_sim.language.reading import alt, dests

    language = en_parse._language()
    templates = [*lexicon.HIT, *lexicon.HIT_HARD, *lexicon.HIT_LIGHT, *lexicon.LAND, *lexicon.PASSIVE_HIT]
    for kind in STATES:
        templates += [*lexicon.STATE[kind], *lexicon.STATE_CAUSED[kind], *lexicon.FUSED[kind],
                      *lexicon.FUSED_PASSIVE[kind]]
    places = alt(dests(language))
    slot = "(?:NP|it)"
    regexes = []
    for t in sorted(set(templates), key=len, reverse=True):
        regex = re.escape(t.lower())
        for s in ("{o}", "{a}"):
            regex = regex.replace(re.escape(s), slot)
        regexes.append(regex.replace(re.escape("{d}"), rf"(?:NP|{places})"))
    vp = re.compile(r"(?<![a-z'])(?:" + "|".join(regexes) + r")(?![a-z'])")
    place = re.compile(rf"(?<![a-z']){en_parse.place_pattern()}(?![a-z'])")
    degree = [w.lower() for w in (*lexicon.HARD_POST, *lexicon.LIGHT_POST)]
    degree += [" " + w.lower() for w in (*lexicon.HARD_PRE, *lexicon.LIGHT_PRE)]
    return vp, place, sorted(degree, key=len, reverse=True)


def _frame_en(text: str) -> str:
    from bila_sim.language.en import lexicon
    from bila_sim.language.en import parse as en_parse
    from bila_sim.language.reading import Reader

    vp, place, degree = _en_tables()
    body = text.lower().rstrip(".")
    for hedge in sorted(lexicon.HEDGE, key=len, reverse=True):
        if body.startswith(hedge.lower()):
            body = body[len(hedge):]
            break
    r = Reader(en_parse._language())
    body = en_parse._np_regex().sub(lambda m: (en_parse._noun_phrase(m, r), "NP")[1], body)
    body = place.sub("NP", body)
    body = vp.sub("VP", body)
    for w in degree:  # before or after the verb phrase
        body = body.replace(w + " VP", " VP").replace("VP" + w, "VP")
    return " ".join(body.split())


@cache
def _ja_tables() -> tuple[re.Pattern[str], re.Pattern[str], str]:
    from bila_sim.facts import STATES
    from bila_sim.language.ja import lexicon
    from bila_sim.language.ja import parse as ja_parse
    from bila_sim.language.ja.realise import conjugate
    from bila_sim.language.reading import alt, dests

    language = ja_parse._language()
    preds = [*lexicon.HIT, *lexicon.HIT_HARD, *lexicon.HIT_LIGHT, *lexicon.LAND]
    for kind in STATES:
        preds += [*lexicon.STATE[kind], *lexicon.STATE_CAUSED[kind], *lexicon.FUSED[kind]]
    places = alt(dests(language))
    degree = alt((*lexicon.HARD, *lexicon.LIGHT))
    regexes = []
    for comp, verb, cls in sorted(set(preds), key=lambda p: -len(p[0] + p[1])):
        renyou, te = conjugate(verb, cls)
        forms = alt({verb, renyou + "ます", te, renyou})
        regex = re.escape(comp).replace(re.escape("{o}"), "NP").replace(re.escape("{d}"), f"(?:NP|{places})")
        regexes.append(regex + f"(?:{degree})?" + forms)
    boards = alt(w for ws in lexicon.BOARD.values() for w in ws)
    place = re.compile(f"{places}(?:の{boards})?")
    return re.compile("|".join(regexes)), place, degree


def _frame_ja(text: str) -> str:
    from bila_sim.language.ja import lexicon
    from bila_sim.language.ja import parse as ja_parse
    from bila_sim.language.reading import Reader

    vp, place, _ = _ja_tables()
    body = text.rstrip("。")
    for hedge in sorted(lexicon.HEDGE, key=len, reverse=True):
        if body.startswith(hedge):
            body = body[len(hedge):]
            break
    r = Reader(ja_parse._language())
    body = ja_parse._np_regex().sub(lambda m: (ja_parse._noun_phrase(m, r), "NP")[1], body)
    body = place.sub("NP", body)
    return vp.sub("VP", body)


def frame(text: str, lang: str) -> str:
    """The frame of one caption (see the module docstring)."""
    return {"en": _frame_en, "ja": _frame_ja}[lang](text)


def count_frames(texts: Iterable[str], lang: str) -> Counter[str]:
    """How many of ``texts`` have each frame."""
    return Counter(frame(t, lang) for t in texts)


def misses(counts: Counter[str]) -> list[str]:
    """The targets ``counts`` misses, in words (empty when it meets them all)."""
    total = sum(counts.values())
    out = []
    if len(counts) < MIN_FRAMES:
        out.append(f"{len(counts)} frames, fewer than {MIN_FRAMES}")
    if total:
        top, n = counts.most_common(1)[0]
        if n / total > MAX_SHARE:
            out.append(f"{top!r} has {n / total:.1%} of the captions, over {MAX_SHARE:.0%}")
    return out


def dataset_texts(root: Path, lang: str) -> list[str]:
    """Every caption in ``lang`` of the dataset folder ``root``."""
    from bila_sim.data.shards import DatasetDir, ShardReader

    data, texts = DatasetDir(root), []
    for shard in data.manifest["shards"]:
        with ShardReader(root / shard["file"]) as reader:
            for row in range(len(reader)):
                texts += [c.text for c in reader.read(row, ["captions"])["captions"] if c.lang == lang]
    return texts


def table(counts: Counter[str], top: int | None = None) -> str:
    """The frames most common first: count, share, frame."""
    total = sum(counts.values()) or 1
    lines = [f"{'count':>6} {'share':>6}  frame"]
    lines += [f"{n:>6} {n / total:>6.1%}  {f}" for f, n in counts.most_common(top)]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("dataset", type=Path)
    parser.add_argument("--lang", choices=("en", "ja"), action="append",
                        help="a language to count (repeatable; default: both)")
    parser.add_argument("--top", type=int, default=20, help="rows of the table to print (0: all)")
    args = parser.parse_args(argv)
    failed = False
    for lang in args.lang or ["en", "ja"]:
        counts = count_frames(dataset_texts(args.dataset, lang), lang)
        print(f"== {lang}: {sum(counts.values())} captions, {len(counts)} frames")
        print(table(counts, args.top or None))
        for miss in misses(counts):
            print(f"MISSED ({lang}): {miss}")
            failed = True
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
