"""Automatic error analysis of a captioner's worst predictions, in the categories of the NNFCM paper.

The paper sorts its lowest-scoring test sentences by hand into four kinds of
error. Here every reference caption was generated from the episode's outcome
record, so the same sorting can be decided from that record instead of by a
person: `categorize` reads what a predicted sentence states with the metrics'
own readers (`bila_sim.language.parse.predicted_kinds`,
`bila_sim.language.parse.involved_objects`) and compares it with the outcomes,
`error_analysis` applies it to the N lowest CIDEr-D episodes of a run, and
`write_error_analysis` writes ``error_analysis.md``.

The categories, each tested only when the earlier ones pass:

1. ``serious collision description error``: collision vs. safe is wrong, or a
   major outcome (tips over, falls off, rolls, knocks) that every reference
   states (`required`) is not stated, or one that did not happen is.
2. ``obstacle description error``: the primary obstacle (the one every
   reference names, `bila_sim.language.primary_object`) is not named.
3. ``over/under generation``: outcome kinds or objects that are not in the
   record are stated, or a clause is said twice (English; a decoder caught in a
   loop, which no reference does), or an outcome every reference states
   (`bila_sim.language.grammar.required`) is left out.
4. ``others``: everything the record holds is stated; the sentence differs
   from the references only in wording.

The grammar words a knock like a hit ("crash into the cup"), so a sentence
cannot say *that* a knock happens, only name what was struck: a knock counts as
stated when the object it strikes is named, and a knock the record lacks shows
up as an object that is not in the record (category 3).
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from bila_model.metrics import COLLISION_KINDS, MAJOR_STATES, GroundTruth, predicted_kinds
from bila_sim import ConfigError, DatasetDir, DatasetError
from bila_sim.data import evaluation_names, read_metrics, read_predictions
from bila_sim.facts import FIRST_OBSTACLE_ID, INTERACTIONS, OUTCOME_VERBS, STATES, TARGET_ID, Outcome, is_collision
from bila_sim.language import display_name, involved_objects, primary_object, required
from bila_sim.language import get as get_language

SERIOUS = "serious collision description error"
OBSTACLE = "obstacle description error"
OVER_UNDER = "over/under generation"
OTHERS = "others"
CATEGORIES = (SERIOUS, OBSTACLE, OVER_UNDER, OTHERS)
"""In priority order: an episode gets the first one whose test it fails."""

DEFINITIONS = {
    SERIOUS: "The prediction gets collision vs. safe wrong (it states no contact, or says the placement is safe, "
             "when the robot touches an obstacle; or it states a contact when nothing is touched), or it misses "
             "a major outcome that every reference states (tips over, falls off, rolls; a knock when the object it "
             "strikes is not named; `required`), or it states a major outcome the record does not have. Decided with "
             "`predicted_kinds` and `involved_objects` against the outcome kinds.",
    OBSTACLE: "The collision is right but the primary obstacle (the lands_on object, else the target's first hit, "
              "else the hand's or arm's first hit: the one every reference names, `primary_object`) is not "
              "named; the reason names any object said in its place (named, but not in the outcome record).",
    OVER_UNDER: "Collision, major outcomes and the primary obstacle are right, but the prediction says more than "
                "the record (over: outcome kinds such as a push or a landing, or objects, that the record does "
                "not have; or, in English, the same clause with its subject twice, 'the mug will topple over "
                "... the mug will topple over', which no reference does) or less (under: it leaves out an "
                "outcome that `required(outcomes)` says every reference states, such as the hit that causes a "
                "tip-over, or the target's slide after a safe placement).",
    OTHERS: "None of the above: everything the record requires is stated and nothing more; the sentence differs "
            "from the references in wording, order or which optional minor outcomes it mentions.",
}
_KIND_PHRASES = {**{kind: OUTCOME_VERBS[kind] for kind in STATES}, "hit": "is hit", "lands_on": "lands on something"}
"""What a sentence claims when it states a kind without saying of what (``predicted_kinds`` has no subjects): a
change of state in its one label (`bila_sim.facts.OUTCOME_VERBS`), an interaction without its other party."""


@dataclass(frozen=True)
class ErrorRow:
    """One analysed episode: its score, category, why (machine-made), the prediction and a reference."""

    episode: int
    cider: float
    category: str
    reason: str
    prediction: str
    reference: str


@dataclass(frozen=True)
class ErrorAnalysis:
    """The N lowest CIDEr-D episodes of a run, each in one category, lowest score first.

    ``scored`` is how many episodes the scores covered (the population the N were taken from),
    ``source`` says where the predictions came from, for the report's heading.
    """

    rows: list[ErrorRow]
    scored: int
    lang: str
    source: str = ""

    def counts(self) -> dict[str, int]:
        """Episodes per category, every category present (zeros too), in priority order."""
        return {c: sum(r.category == c for r in self.rows) for c in CATEGORIES}


# ---- ground truth ---------------------------------------------------------------------------


def load_ground_truth(data_dir: str | Path, episodes: Sequence[int]) -> dict[int, GroundTruth]:
    """The ground truth of ``episodes``, read from the shards' outcome and instance tables only (no images,
    so a whole split takes a second, and nothing is written into the dataset folder)."""
    data = DatasetDir(data_dir)
    wanted = {int(k) for k in episodes}
    truth: dict[int, GroundTruth] = {}
    for k, f in data.read_episodes(wanted, ("instances", "outcomes", "collision")):
        truth[k] = GroundTruth(list(f["outcomes"]), {i.id: i.name for i in f["instances"]}, bool(f["collision"]))
    missing = sorted(wanted - set(truth))
    if missing:
        raise DatasetError(f"episodes {missing[:3]} are not in {data.path}; pass the dataset the run was evaluated on")
    return truth


# ---- one episode ----------------------------------------------------------------------------


def _name(i: int, names: Mapping[int, str]) -> str:
    return "the " + display_name(names[i], "en")


def describe_outcome(o: Outcome, names: Mapping[int, str]) -> str:
    """An outcome as a short English clause for a reason ("the robot's hand hits the white cup")."""
    subject = _name(o.subject, names)
    if o.kind in INTERACTIONS:
        return f"{subject} {OUTCOME_VERBS[o.kind]} {_name(o.object, names)}"
    return f"{subject} {_KIND_PHRASES[o.kind]}"


def _said_kind(kind: str) -> str:
    """The kind as `predicted_kinds` reports it: a knock is stated with a hit's words."""
    return "hit" if kind == "knocks" else kind


def _is_stated(o: Outcome, kinds: set[str], mentioned: set[str], names: Mapping[int, str]) -> bool:
    """Whether a sentence with these kinds and objects states outcome ``o``: its kind, and for an
    interaction also its obstacle by name."""
    if _said_kind(o.kind) not in kinds:
        return False
    return o.kind not in INTERACTIONS or names[o.object] in mentioned


def _objects(names: list[str]) -> str:
    """Objects as a reason lists them: the mug; the mug and the bowl; the mug, the bowl and the lemon."""
    said = [f"the {display_name(n, 'en')}" for n in names]
    return " and ".join([", ".join(said[:-1]), said[-1]] if len(said) > 1 else said)


def repeated_clauses(text: str, lang: str) -> list[tuple[str, int]]:
    """Clauses with their own subject ("the mug will topple over", cut by the language's own joiners:
    `bila_sim.language.Language.clauses`) that a sentence says more than once, with how often, in order
    of first mention; ``[]`` for Japanese, whose clauses are not cut.

    No reference repeats such a clause (each states every outcome once), while a decoder caught in a loop
    does ("... and the mug will topple over and the mug will topple over ...").
    """
    counts = Counter(get_language(lang).clauses(text))
    return [(c, k) for c, k in counts.items() if k > 1]


def _missed_major(o: Outcome, kinds: set[str], mentioned: set[str], names: Mapping[int, str]) -> bool:
    """Whether major outcome ``o`` happened but is not stated (a knock: its struck object is not named)."""
    if o.kind == "knocks":
        return names[o.object] not in mentioned
    return o.kind in MAJOR_STATES and o.kind not in kinds


def _serious(truth: GroundTruth, kinds: set[str], mentioned: set[str]) -> str | None:
    """Why the collision or a major outcome is wrong, or ``None``."""
    said_collision = bool(kinds & COLLISION_KINDS)
    if truth.collision and (not said_collision or "safe" in kinds):  # categorize checks there is a primary
        primary = primary_object(truth.outcomes, truth.names)
        said = "says the placement is safe" if "safe" in kinds else "states no contact"
        return f"{said}, the record says the {display_name(primary, 'en')} is hit"
    if not truth.collision and said_collision:
        named = sorted(mentioned - {truth.names[TARGET_ID]})
        return "states a collision" + (f" with {_objects(named)}" if named else "") + ", the record has no contact"
    must = [truth.outcomes[i] for i in sorted(required(truth.outcomes))]
    problems = [f"omits that {describe_outcome(o, truth.names)}" for o in must
                if _missed_major(o, kinds, mentioned, truth.names)]
    happened = {o.kind for o in truth.outcomes}
    problems += [f"states that something {_KIND_PHRASES[k]}, which does not happen"
                 for k in MAJOR_STATES if k in kinds and k not in happened]
    return "; ".join(dict.fromkeys(problems)) or None


def _not_in_record(truth: GroundTruth, mentioned: set[str]) -> list[str]:
    """Objects named that no outcome involves (the target aside), sorted."""
    involved = {truth.names[TARGET_ID]}
    involved |= {truth.names[i] for o in truth.outcomes for i in (o.subject, o.object) if i >= FIRST_OBSTACLE_ID}
    return sorted(mentioned - involved)


def _obstacle(truth: GroundTruth, mentioned: set[str]) -> str | None:
    """Why the primary obstacle is missing (and what is named instead), or ``None``."""
    primary = primary_object(truth.outcomes, truth.names)
    if primary is None or primary in mentioned:
        return None
    wrong = _not_in_record(truth, mentioned)
    if wrong:
        return f"names {_objects(wrong)}, the record says the {display_name(primary, 'en')}"
    return f"does not name the {display_name(primary, 'en')}, the obstacle of the first contact"


def _over_under(prediction: str, lang: str, truth: GroundTruth, kinds: set[str], mentioned: set[str]) -> str | None:
    """What is stated beyond the record, and which required outcomes are left out, or ``None``."""
    happened = {_said_kind(o.kind) for o in truth.outcomes}
    problems = [f"states that something {_KIND_PHRASES[k]}, which the record does not have"
                for k in sorted(kinds - happened - {"safe"})]
    extra = _not_in_record(truth, mentioned)
    if extra:
        problems.append(f"names {_objects(extra)}, which no outcome involves")
    problems += [f"repeats '{clause}' ({k} times)" for clause, k in repeated_clauses(prediction, lang)]
    problems += [f"omits that {describe_outcome(truth.outcomes[i], truth.names)}, which every reference states"
                 for i in sorted(required(truth.outcomes))
                 if not _is_stated(truth.outcomes[i], kinds, mentioned, truth.names)]
    return "; ".join(problems) or None


def categorize(prediction: str, truth: GroundTruth, lang: str = "en") -> tuple[str, str]:
    """(category, reason) of one predicted sentence against its episode's record; see the module doc."""
    get_language(lang)  # an unknown code: UnknownNameError, naming the registered ones
    if truth.collision != is_collision(truth.outcomes):
        raise ConfigError(f"the ground truth says collision={truth.collision} but its outcomes say "
                         f"{is_collision(truth.outcomes)}; build it from one episode's record (`ground_truth`)")
    kinds = predicted_kinds(prediction, lang)
    mentioned = involved_objects(prediction, lang)
    reason = _serious(truth, kinds, mentioned)
    if reason:
        return SERIOUS, reason
    reason = _obstacle(truth, mentioned)
    if reason:
        return OBSTACLE, reason
    reason = _over_under(prediction, lang, truth, kinds, mentioned)
    if reason:
        return OVER_UNDER, reason
    return OTHERS, "states what the record holds; differs from the references in wording"


# ---- a run's worst episodes -----------------------------------------------------------------


def _check_predictions(predictions: Sequence[Mapping], cider: Mapping[int, float],
                       truth: Mapping[int, GroundTruth], n: int) -> None:
    """Refuse input that would make the selection silently wrong, naming the first bad episode."""
    if n < 1:
        raise ConfigError(f"n must be at least 1 (got {n}): it is how many lowest CIDEr-D episodes to analyse")
    if len(predictions) < n:
        raise ConfigError(f"n={n} but there are only {len(predictions)} predictions; pass n <= {len(predictions)}")
    seen: set[int] = set()
    for p in predictions:
        if not {"episode", "prediction", "references"} <= set(p):
            raise ConfigError(f"prediction {p!r} lacks 'episode', 'prediction' or 'references'; "
                             "pass the rows of a predictions-SPLIT-beamB.json file")
        k = int(p["episode"])
        if k in seen:
            raise ConfigError(f"episode {k} has two predictions; pass each episode once")
        seen.add(k)
        if k not in cider:
            raise ConfigError(f"episode {k} has no CIDEr-D score; pass the per_item CIDEr-D of the same split")
        if k not in truth:
            raise ConfigError(f"episode {k} has no ground truth; load it from the dataset the run was evaluated on")


def error_analysis(predictions: Sequence[Mapping], cider: Mapping[int, float], truth: Mapping[int, GroundTruth],
                   n: int = 50, lang: str = "en", source: str = "") -> ErrorAnalysis:
    """Categorize the ``n`` predictions with the lowest CIDEr-D (ties: lower episode id first).

    ``predictions`` are rows ``{"episode", "prediction", "references"}`` (a predictions JSON file),
    ``cider`` and ``truth`` are keyed by episode id.
    """
    _check_predictions(predictions, cider, truth, n)
    worst = sorted(predictions, key=lambda p: (cider[int(p["episode"])], int(p["episode"])))[:n]
    rows = []
    for p in worst:
        k = int(p["episode"])
        category, reason = categorize(p["prediction"], truth[k], lang)
        rows.append(ErrorRow(k, float(cider[k]), category, reason, p["prediction"],
                             p["references"][0] if p["references"] else ""))
    return ErrorAnalysis(rows, len(predictions), lang, source)


def read_evaluation(run: str | Path, name: str = "test-beam1") -> tuple[list[dict], dict[int, float]]:
    """The prediction rows and per-episode CIDEr-D (by episode id) of the evaluation ``name`` in ``run``:
    its ``predictions-{name}.json`` and ``metrics-{name}.json``, that `bila_model.evaluate.evaluate` writes."""
    metrics = read_metrics(run, name) if name in evaluation_names(run) else None
    if metrics is None:
        raise ConfigError(f"{run} has no predictions and metrics of {name}: evaluate the run first "
                          f"(`bila-model evaluate --run {run}`)")
    predictions = [{"episode": p.episode, "prediction": p.prediction, "references": p.references}
                   for p in read_predictions(run, name)]
    return predictions, {k: float(v) for k, v in metrics.per_item["CIDEr-D"].items()}


def run_error_analysis(run: str | Path, name: str = "test-beam1", n: int = 50,
                       data_dir: str | Path | None = None) -> ErrorAnalysis:
    """`error_analysis` of a captioner run's evaluation ``name`` (see `read_evaluation`), with the ground
    truth of its dataset (``data_dir``, default the one in the run's config) and its caption language."""
    path = Path(run) / "config.json"
    if not path.exists():
        raise ConfigError(f"{run} is not a run folder (no config.json); pass a captioner run that was evaluated")
    config = json.loads(path.read_text(encoding="utf-8"))
    predictions, cider = read_evaluation(run, name)
    truth = load_ground_truth(data_dir or config["data"], [int(p["episode"]) for p in predictions])
    return error_analysis(predictions, cider, truth, n, config["lang"], f"{run} ({name})")


# ---- the report -----------------------------------------------------------------------------


def _cell(text: str) -> str:
    """Text that cannot break a markdown table row."""
    return text.replace("|", "\\|").replace("\n", " ")


def error_analysis_markdown(analysis: ErrorAnalysis) -> str:
    """The report: summary table, how each category is decided, one row per episode."""
    n = len(analysis.rows)
    source = f" of {analysis.source}" if analysis.source else ""
    lines = [f"# Error analysis: the {n} lowest CIDEr-D predictions", "",
             f"The {n} predictions with the lowest CIDEr-D among the {analysis.scored} episodes{source} "
             f"(language: {analysis.lang}; ties broken by episode id), each assigned one category from its "
             "episode's outcome record by `bila_model.experiments.analysis`; no hand labels.", "",
             "| category | count | share |", "|---|---:|---:|"]
    lines += [f"| {c} | {k} | {100 * k / n:.1f} % |" for c, k in analysis.counts().items()]
    lines += [f"| total | {n} | 100.0 % |", "", "## Categories", "",
              "Each episode gets the first category, in this order, whose test it fails.", ""]
    lines += [f"{i}. **{c}**: {DEFINITIONS[c]}" for i, c in enumerate(CATEGORIES, 1)]
    lines += ["", "## Episodes", "", "| # | episode | CIDEr-D | category | reason | prediction | first reference |",
              "|---:|---:|---:|---|---|---|---|"]
    lines += [f"| {i} | {r.episode} | {r.cider:.3f} | {r.category} | {_cell(r.reason)} | {_cell(r.prediction)} | "
              f"{_cell(r.reference)} |" for i, r in enumerate(analysis.rows, 1)]
    return "\n".join(lines) + "\n"


def write_error_analysis(analysis: ErrorAnalysis, out_dir: str | Path) -> Path:
    """Write ``error_analysis.md`` into ``out_dir`` (an existing folder); returns its path."""
    out_dir = Path(out_dir)
    if not out_dir.is_dir():
        raise ConfigError(f"{out_dir} is not a folder; create it first")
    path = out_dir / "error_analysis.md"
    path.write_text(error_analysis_markdown(analysis), encoding="utf-8")
    return path
