"""The independent truth check (`bila_sim.data.independent`): it uses none of the grammar's definitions,
its report is well formed and finds every claim of a generated dataset true, and it really catches
falsehoods: facts made false by construction on real episodes (an edge far from every edge, a reversed
order, a cause contradicted by a much stronger contact, a major outcome removed from every caption) are
each flagged."""

from __future__ import annotations

import ast
import dataclasses
import itertools
import re
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

import bila_sim.data.independent as independent
from bila_sim.cli import main
from bila_sim.data.independent import FALSE, TRUE, Episode, polygon_gap, unstated_majors
from bila_sim.data.independent_hedges import independent_check
from bila_sim.data.shards import DatasetDir, EpisodeRecord
from bila_sim.facts import FIRST_OBSTACLE_ID, FOREARM_ID, HAND_ID, INTERACTIONS, STATES, ContactEvent, Outcome
from bila_sim.world.catalog import DESTINATIONS
from bila_sim.world.scene import make_scene

FORBIDDEN = ("bila_sim.language.relations", "bila_sim.language.truth", "bila_sim.language.parse",
             "bila_sim.world.view")


@pytest.fixture(scope="module")
def episodes(tiny_data: Path) -> list[Episode]:
    data = DatasetDir(tiny_data)
    out = []
    for shard in data.manifest["shards"]:
        for k in range(shard["first_index"], shard["first_index"] + shard["attempts"]):
            try:
                out.append(Episode(data.record(k)))
            except Exception as error:  # a rejected attempt has no record
                assert "rejected" in str(error)
    return out


def _unique(e: Episode) -> list[int]:
    """The obstacles whose type is unique in the episode (a bare name then denotes them alone)."""
    counts = Counter(e.names[i] for i in e.solids)
    return [i for i in e.obstacles if counts[e.names[i]] == 1]


def _fact(e: Episode, o: Outcome) -> str:
    """The outcome fact of ``o`` with bare names (the instances table names the robot hand and forearm)."""
    n = e.names
    return f"{o.kind}({n[o.subject]})" if o.kind in STATES else f"{o.kind}({n[o.subject]},{n[o.object]})"


def _alone(e: Episode, o: Outcome) -> bool:
    """Whether no other stored outcome reads as the same fact (so a fact of it names it alone)."""
    return sum(_fact(e, x) == _fact(e, o) for x in e.record.outcomes) == 1


def test_the_checker_imports_none_of_the_grammars_definitions():
    tree = ast.parse(Path(independent.__file__).read_text(encoding="utf-8"))
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)} | {
        a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert not {m for m in imported if m.startswith(FORBIDDEN) or m.endswith(".parse")}, imported
    language = [n for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module.startswith("bila_sim.language")]
    assert {(n.module, a.name) for n in language for a in n.names} == {
        ("bila_sim.language.fact_strings", "split_fact"), ("bila_sim.language.fact_strings", "split_order_fact")}


def test_the_hedge_checker_imports_none_of_the_grammars_definitions():
    path = Path(independent.__file__).with_name("independent_hedges.py")
    tree = ast.parse(path.read_text(encoding="utf-8"))
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    grammar = ("bila_sim.language.bands", "bila_sim.language.grammar")
    assert not {m for m in imported if m.startswith((*FORBIDDEN, *grammar))}
    language = [n for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module.startswith("bila_sim.language")]
    assert {(n.module, a.name) for n in language for a in n.names} == {
        ("bila_sim.language.fact_strings", "split_fact"), ("bila_sim.language.fact_strings", "split_band_fact")}


def test_footprint_gaps_and_the_open_sides_of_every_furniture():
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32)
    assert polygon_gap(square, square + (3, 0)) == pytest.approx(2.0)
    assert polygon_gap(square, square + (0.5, 0.5)) == 0.0
    assert polygon_gap(square, np.array([[-1, 0.4], [2, 0.4], [2, 0.6], [-1, 0.6]], np.float32)) == 0.0  # a cross
    for dest in DESTINATIONS:
        scene = make_scene(0, destination=dest.name, n_obstacles=0, settle_seconds=0.0, image_size=32)
        boards = independent.furniture_boards(scene.model, scene.data, dest.name)
        assert [b.top for b in boards] == sorted(dest.boards)
        sides = {tuple(sorted(name for _, _, name in b.sides)) for b in boards}
        assert sides == ({("front",)} if dest.name == "two_board_shelf" else {("back", "front", "left", "right")})


def test_the_report_is_well_formed(tiny_data: Path, episodes: list[Episode]):
    report = independent_check(tiny_data, examples=2, progress=False)
    data = DatasetDir(tiny_data)
    assert report.episodes == data.manifest["episodes"] == len(episodes)
    hedged = [c for e in episodes if (f := data.futures(e.record.index)) is not None for c in f.captions]
    assert hedged  # the tiny dataset has futures: their hedged references are checked too
    captions = [c for e in episodes for c in e.record.captions] + hedged
    assert report.captions == len(captions)
    facts = Counter(f.partition("(")[0] for c in captions for f in c.facts)
    assert {k: t.claims for k, t in report.tallies.items()} == dict(facts)
    for t in report.tallies.values():
        assert t.claims == t.true + t.doubtful + t.false + t.unchecked
    kept = Counter((f.verdict, f.fact.partition("(")[0]) for f in report.findings)
    assert all(n <= 2 for n in kept.values()) and {v for v, _ in kept} <= {"false", "doubtful", "unstated"}
    assert 0 <= report.unstated <= report.majors
    assert report.passed == (not any(t.false for t in report.tallies.values()) and report.unstated == 0)
    # What the generator writes, an independent check finds true, and every major outcome said.
    assert report.passed, [f for f in report.findings if f.verdict != "doubtful"]


def test_the_command_line_prints_the_table_and_fails_on_a_false_claim(tiny_data, monkeypatch, capsys):
    # the ordinary checks are test_dataset's; here only what --independent adds
    monkeypatch.setattr(sys.modules["bila_sim.data.validate"], "validate", lambda path: [f"{path}: valid"])
    status = main(["validate", str(tiny_data), "--independent"])
    out = capsys.readouterr().out
    report = independent_check(tiny_data, progress=False)
    assert status == (0 if report.passed else 1) == 0, out
    assert "independent check:" in out and "claims" in out and "unchecked" in out
    assert all(f"\n{kind:<10}" in out for kind in report.tallies)


def test_an_edge_far_from_every_edge_and_a_far_neighbour_are_false(episodes: list[Episode]):
    far = [(e, i) for e in episodes for i in _unique(e) if e.support[i] is not None
           and float(e.edge(i).measured.split()[0]) > 0.15]
    assert far, "no obstacle stands 15 cm from every open edge in the tiny dataset"
    for e, i in far[:5]:
        assert e.check(f"edge({e.names[i]})").verdict == FALSE
    apart = [(e, i, j) for e in episodes for i, j in itertools.permutations(_unique(e), 2)
             if e.gap(i, j) > 0.2 and e.support[i] is e.support[j]]
    assert apart
    for e, i, j in apart[:5]:
        judged = e.check(f"next_to({e.names[i]},{e.names[j]})")
        assert judged.verdict == FALSE and "gap" in judged.measured


def test_left_and_right_reversed_and_between_outside_the_segment_are_false(episodes: list[Episode]):
    pairs = [(e, i, j) for e in episodes for i, j in itertools.permutations(_unique(e), 2) if e.u[j] - e.u[i] > 30]
    assert pairs
    for e, i, j in pairs[:5]:  # i is clearly left of j
        assert e.check(f"left_of({e.names[i]},{e.names[j]})").verdict == TRUE
        assert e.check(f"right_of({e.names[i]},{e.names[j]})").verdict == FALSE
    outside = []
    for e in episodes:
        for n, a, b in itertools.permutations(_unique(e), 3):
            ca, cb, cn = (e.solids[k].middle for k in (a, b, n))
            t = float((cn - ca) @ (cb - ca) / ((cb - ca) @ (cb - ca)))
            if t < -0.2 or t > 1.2:
                outside.append((e, n, a, b))
    assert outside
    for e, n, a, b in outside[:5]:
        assert e.check(f"between({e.names[n]},{e.names[a]},{e.names[b]})").verdict == FALSE


def test_a_locator_that_picks_out_the_other_instance_is_false(episodes: list[Episode]):
    pairs = [(e, i, j) for e in episodes for i, j in itertools.permutations(e.obstacles, 2)
             if e.names[i] == e.names[j] and e.u[j] - e.u[i] > 30 and Counter(e.names.values())[e.names[i]] == 2]
    assert pairs, "no two obstacles of one type in the tiny dataset"
    for e, i, j in pairs:  # i is the left one of the two
        name = e.names[i]
        assert {k: d.verdict for k, d in e.denote(f"{name}@left").items()} == {i: TRUE, j: FALSE}
        assert e.check(f"ref({name},left)").verdict == e.check(f"ref({name},right)").verdict == TRUE
        for o in e.record.outcomes:  # an outcome of the right one alone, told of "the one on the left"
            if o.kind in STATES and o.subject == j and not any(x.kind == o.kind and x.subject == i
                                                               for x in e.record.outcomes):
                assert e.check(f"{o.kind}({name}@left)").verdict == FALSE


def test_a_reversed_order_and_an_outcome_that_did_not_happen_are_false(episodes: list[Episode]):
    found = 0
    for e in episodes:
        for p, q in itertools.permutations(e.record.outcomes, 2):
            if p.step < q.step and _alone(e, p) and _alone(e, q):
                assert e.check(f"then({_fact(e, p)};{_fact(e, q)})").verdict == TRUE
                assert e.check(f"then({_fact(e, q)};{_fact(e, p)})").verdict == FALSE
                found += 1
    assert found
    e = next(e for e in episodes if _unique(e) and not any(o.subject == HAND_ID for o in e.record.outcomes))
    assert e.check(f"hit(hand,{e.names[_unique(e)[0]]})").verdict == FALSE
    assert e.check(f"place({e.names[4]},not_{e.record.destination})").verdict == FALSE


def test_a_cause_contradicted_by_a_much_stronger_contact_is_false(episodes: list[Episode]):
    tried = 0
    for e in episodes:
        outcomes = e.record.outcomes
        for q in outcomes:
            p = outcomes[q.cause] if q.cause >= 0 else None
            if p is None or p.kind not in INTERACTIONS or not q.evidenced or not (_alone(e, p) and _alone(e, q)):
                continue
            fact = f"so({_fact(e, p)};{_fact(e, q)})"
            if e.check(fact).verdict != TRUE:
                continue
            other = next(i for i in (HAND_ID, FOREARM_ID, *e.obstacles) if i not in (p.subject, p.object, q.subject))
            own = max(ev.impulse for ev in e.record.events if {ev.a, ev.b} == {p.subject, p.object})
            a, b = sorted((other, q.subject))
            stronger = ContactEvent(a, b, q.step, q.step, 100.0, (0.0, 0.0, 0.0), 6 * own + 0.01)
            changed = Episode(dataclasses.replace(e.record, events=(*e.record.events, stronger)))
            judged = changed.check(fact)
            assert judged.verdict == FALSE and "but" in judged.measured, judged
            if q.step > p.step:
                assert e.check(f"so({_fact(e, q)};{_fact(e, p)})").verdict == FALSE  # told backwards
            tried += 1
    assert tried, "no evidenced cause told with 'so' in the tiny dataset"


def _without(record: EpisodeRecord, lang: str, name: str, kind: str) -> EpisodeRecord:
    """``record`` with every fact of ``kind`` whose subject is called ``name`` (and every order fact
    that tells one) taken out of the ``lang`` captions."""
    said = re.compile(rf"\b{kind}\({re.escape(name)}[,@)]")
    captions = tuple(dataclasses.replace(c, facts=tuple(f for f in c.facts if not said.search(f)))
                     if c.lang == lang else c for c in record.captions)
    return dataclasses.replace(record, captions=captions)


def test_a_major_outcome_no_caption_states_is_found(episodes: list[Episode]):
    majors = [(e, o) for e in episodes for o in e.record.outcomes
              if o.kind in independent.MAJOR and o.subject >= FIRST_OBSTACLE_ID]
    assert majors, "no obstacle tips over, falls off, rolls or knocks in the tiny dataset"
    for e, o in majors[:5]:
        name = e.names[o.subject]
        record = _without(e.record, "ja", name, o.kind)
        said = f"{o.kind}({name}" + (f",{e.names[o.object]})" if o.kind == "knocks" else ")")
        assert ("ja", said) in unstated_majors(record)
        assert {lang for lang, _ in set(unstated_majors(record)) - set(unstated_majors(e.record))} <= {"ja"}
