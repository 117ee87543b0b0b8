"""Caption metrics: the paper's n-gram scores, and grounded accuracies that n-gram scores miss.

N-gram scores (`CaptionScorer`)
-------------------------------
BLEU-4, METEOR, ROUGE-L and CIDEr-D, computed by pycocoevalcap's own classes
(``Bleu(4)``, ``Meteor()``, ``Rouge()``, ``Cider()``; its ``Cider`` is CIDEr-D:
clipped n-gram counts and a Gaussian length penalty) so that the numbers are
comparable with published ones. Corpus scores are reported x100, like the
paper's table; per-item scores are left as the scorers return them (for paired
significance tests). The corpus BLEU-4 and METEOR are computed from statistics
pooled over the set, so they are not the means of their per-item scores;
ROUGE-L and CIDEr-D are.

A whole split is scored in one call of each scorer, never in pieces: CIDEr-D
takes its IDF weights from the reference sets being scored, so one item scored
alone gets 0 (every n-gram of its references has document frequency 1 of 1,
IDF log(1/1) = 0) and a subset scores differently from the same items inside
the split.

English text goes through pycocoevalcap's `PTBTokenizer` (Stanford CoreNLP:
lower-cased, punctuation removed). It and METEOR run on Java (``java`` on
PATH). The tokenizer starts one JVM per call and writes its input to a
temporary file beside its jar, so pycocoevalcap must be installed somewhere
writable (a virtual environment, not a root-owned system site-packages).
METEOR is one long-lived JVM (about 11 s to start: it loads a 60 MB paraphrase
table), so a scorer starts it on first use, reuses it for every later call
and stops it in `CaptionScorer.close`.

Japanese has no spaces: it is tokenised with SudachiPy in split mode C with
the core dictionary (both ship with ``pip install -e '.[ja]'``; mode C keeps
compound nouns such as ペットボトル whole), punctuation (、。！？ and ASCII) is
dropped and the tokens are space-joined before BLEU, ROUGE-L and CIDEr-D.
METEOR's synonym and paraphrase tables are English only, so it is ``None`` for
Japanese.

Grounded scores (`grounded_scores`)
-----------------------------------
Every reference caption is generated from the episode's outcome list, so a
prediction can be checked against what happened rather than against other
sentences: precision, recall and F1 of the obstacles it says take part
(``obstacle``) and of the (object, change of state) pairs it states
(``consequence``), whether it tells events in the order they happen
(``order``), and whether it states a contact exactly when one happens
(``collision``). They are built so that the cheap tricks lose: naming every
obstacle costs precision, a constant consequence is wrong of most objects, and
``collision`` is reported on splits with safe episodes. The statements are read
with the language's parser (`bila_sim.language.parse`), exact on any sentence
the grammar could have written (``parsed`` says how many were), so they read the
captions' language, not a paraphrase of it. `stated_facts` is that reading, which the
scores against an episode's noisy rollouts (`bila_model.chance`) share.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from types import TracebackType

import numpy as np
from pycocoevalcap.bleu.bleu import Bleu
from pycocoevalcap.cider.cider import Cider
from pycocoevalcap.meteor.meteor import Meteor
from pycocoevalcap.rouge.rouge import Rouge
from pycocoevalcap.tokenizer import ptbtokenizer
from pycocoevalcap.tokenizer.ptbtokenizer import PTBTokenizer

from bila_sim.errors import ConfigError, MissingDependencyError
from bila_sim.facts import COLLISION_KINDS, FIRST_OBSTACLE_ID, STATES, Outcome
from bila_sim.language import (
    MAJOR,
    involved_objects,
    kind_positions,
    parses,
    predicted_kinds,
    required,
    stated_consequences,
    tokenize,
)
from bila_sim.language import get as get_language

NGRAM_METRICS = ("BLEU-4", "METEOR", "ROUGE-L", "CIDEr-D")
MAJOR_STATES = tuple(k for k in MAJOR if k in STATES)
"""Consequences the ``outcome`` accuracy checks: tips_over, falls_off, rolls (every caption states them)."""
METEOR_EXIT_SECONDS = 10.0
"""How long `CaptionScorer.close` waits for METEOR's JVM to exit on end of input before killing it."""


@dataclass(frozen=True)
class MetricResult:
    """Corpus scores (percentages; ``None`` where a metric does not apply) and per-item scores.

    ``per_item[metric][key]`` is the score of one item, keyed like the inputs,
    for paired significance tests between two systems on the same split.
    """

    corpus: dict[str, float | None]
    per_item: dict[str, dict[str, float]]


# ---- input checks ---------------------------------------------------------------------------


def _check_inputs(predictions: Mapping[str, str], truth: Mapping[str, object], what: str) -> None:
    """Same keys on both sides and a non-empty prediction for each, naming the first bad key.

    An empty prediction is refused rather than scored as zeros: it means that
    decoding produced nothing or the keys went wrong, which an average would hide.
    """
    for key, text in predictions.items():
        if key not in truth:
            raise ConfigError(f"prediction {key!r} has no {what}")
        if not isinstance(text, str) or not text.strip():
            raise ConfigError(f"prediction {key!r} is empty (got {text!r}); every item needs a sentence")
    for key in truth:
        if key not in predictions:
            raise ConfigError(f"{what} {key!r} has no prediction")


def _check_references(references: Mapping[str, Sequence[str]]) -> None:
    """At least one non-empty reference per key, and a list of them, not one bare string."""
    for key, refs in references.items():
        if isinstance(refs, str):
            raise ConfigError(f"references of {key!r} must be a list of sentences, not one string")
        if not refs:
            raise ConfigError(f"item {key!r} has no reference; every item needs at least one")
        if not all(isinstance(r, str) and r.strip() for r in refs):
            raise ConfigError(f"item {key!r} has an empty reference")


# ---- tokenisation ---------------------------------------------------------------------------


def _require_java() -> None:
    if shutil.which("java") is None:
        raise MissingDependencyError("the PTB tokenizer and METEOR run on Java, and `java` is not on PATH: "
                           "install a Java runtime (e.g. apt-get install openjdk-17-jre-headless)")


def _ptb_tokenize(sentences: dict[tuple[str, int], str]) -> dict[tuple[str, int], str]:
    """pycocoevalcap's PTB tokenisation of every sentence, in one JVM start."""
    folder = os.path.dirname(os.path.abspath(ptbtokenizer.__file__))
    if not os.access(folder, os.W_OK):
        raise MissingDependencyError(f"pycocoevalcap's PTB tokenizer writes a temporary file into {folder}, "
                                     "which is not "
                           "writable: install bila (and pycocoevalcap) into a virtual environment you own")
    _require_java()
    tokens = PTBTokenizer().tokenize({key: [{"caption": text}] for key, text in sentences.items()})
    return {key: tokens[key][0] for key in sentences}


def spaced_tokens(text: str, lang: str) -> str:
    """The language's own tokens joined by spaces (Japanese: SudachiPy mode C, punctuation and spaces
    dropped: the models' tokenizer), for the scorers of every language but English's PTB."""
    return " ".join(tokenize(text, lang))


def _tokenized(predictions: Mapping[str, str], references: Mapping[str, Sequence[str]],
               lang: str) -> tuple[dict[str, list[str]], dict[str, list[str]]]:
    """(res, gts) in pycocoevalcap's shape: key -> [tokenised prediction], key -> tokenised references.

    English predictions and references go through one PTB tokenizer call (one JVM start, not
    two); it tokenises line by line, so the tokens are those of two separate calls.
    """
    sentences = {(key, 0): text for key, text in predictions.items()}
    sentences |= {(key, k + 1): ref for key, refs in references.items() for k, ref in enumerate(refs)}
    tokens = (_ptb_tokenize(sentences) if lang == "en"
              else {k: spaced_tokens(s, lang) for k, s in sentences.items()})
    res = {key: [tokens[key, 0]] for key in predictions}
    gts = {key: [tokens[key, k + 1] for k in range(len(refs))] for key, refs in references.items()}
    return res, gts


# ---- n-gram scores --------------------------------------------------------------------------


class CaptionScorer:
    """BLEU-4, METEOR, ROUGE-L and CIDEr-D of predictions against references.

    Create one, call `score` for every split, then `close` (or use it as a
    context manager): METEOR's JVM is started by the first English `score`
    and kept for the later ones; after `close`, an English `score` starts a
    new one. Not meant to be shared between threads.
    """

    def __init__(self) -> None:
        self._meteor: Meteor | None = None

    def __enter__(self) -> CaptionScorer:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def score(self, predictions: dict[str, str], references: dict[str, list[str]],
              lang: str = "en") -> MetricResult:
        """Score a whole split at once (one call of each scorer).

        Call it with every item of the split: CIDEr-D's IDF comes from the
        reference sets passed here, so scoring items one at a time (each gets
        CIDEr-D 0) or in batches gives different numbers from the split's.
        Keys are item ids; ``references[key]`` holds one or more sentences.
        """
        get_language(lang)  # an unknown code: UnknownNameError, naming the registered ones
        _check_inputs(predictions, references, "references")
        _check_references(references)
        res, gts = _tokenized(predictions, references, lang)
        keys = list(gts)
        bleu, bleu_items = Bleu(4).compute_score(gts, res, verbose=0)
        rouge, rouge_items = Rouge().compute_score(gts, res)
        cider, cider_items = Cider().compute_score(gts, res)
        corpus: dict[str, float | None] = {"BLEU-4": 100 * bleu[3], "METEOR": None,
                                           "ROUGE-L": 100 * float(rouge), "CIDEr-D": 100 * float(cider)}
        per_item = {"BLEU-4": _by_key(keys, bleu_items[3]), "ROUGE-L": _by_key(keys, rouge_items),
                    "CIDEr-D": _by_key(keys, cider_items)}
        if lang == "en":
            meteor, meteor_items = self._meteor_score(gts, res)
            corpus["METEOR"] = 100 * meteor
            per_item["METEOR"] = _by_key(keys, meteor_items)
        return MetricResult(corpus, {m: per_item[m] for m in NGRAM_METRICS if m in per_item})

    def close(self) -> None:
        """Stop METEOR's JVM: end its input (it exits by itself), kill it if it does not."""
        meteor, self._meteor = self._meteor, None
        if meteor is None:
            return
        with meteor.lock:  # not while a score is being read
            process = meteor.meteor_p
            process.stdin.close()
            try:
                process.wait(timeout=METEOR_EXIT_SECONDS)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
            process.stdout.close()
            process.stderr.close()

    @property
    def meteor(self) -> Meteor | None:
        """pycocoevalcap's `Meteor` (its JVM is ``meteor.meteor_p``) once started; ``None`` before
        the first English score and after `close` (a later English score starts a new one)."""
        return self._meteor

    def _meteor_score(self, gts: dict[str, list[str]], res: dict[str, list[str]]) -> tuple[float, list[float]]:
        if self._meteor is None:
            _require_java()
            self._meteor = Meteor()
        try:
            return self._meteor.compute_score(gts, res)
        except ValueError as e:  # an empty line where a number should be: the JVM has died
            process = self._meteor.meteor_p
            if process.poll() is None:
                raise
            raise RuntimeError(f"METEOR's JVM exited (code {process.returncode}): "
                               f"{process.stderr.read().decode(errors='replace')[-2000:]}") from e


def _by_key(keys: list[str], scores: Iterable[float]) -> dict[str, float]:
    return {key: float(s) for key, s in zip(keys, scores, strict=True)}


# ---- grounded scores --------------------------------------------------------------------------

GROUNDED_METRICS = ("obstacle_p", "obstacle_r", "obstacle_f1", "consequence_p", "consequence_r",
                    "consequence_f1", "order", "collision", "parsed")
"""The keys of `grounded_scores` (``grounded_<key>`` in evaluation outputs)."""
HEADLINE_METRICS = (*NGRAM_METRICS, "grounded_obstacle_f1", "grounded_consequence_f1", "grounded_order",
                    "grounded_collision")
"""What a result table shows of an evaluation (its JSON keeps every metric)."""


@dataclass(frozen=True)
class GroundTruth:
    """What happened in one episode: its outcomes, the catalogue name of every instance id
    (hand and forearm as "hand" and "forearm") and whether it collided."""

    outcomes: list[Outcome]
    names: dict[int, str]
    collision: bool

    def touched_obstacles(self) -> tuple[set[str], set[str]]:
        """Catalogue names of the obstacles a caption should say take part in an outcome: (those
        that do, in any outcome; those that every reference names, in the `required` outcomes)."""
        return self._obstacles(self.outcomes), self._obstacles([self.outcomes[i] for i in required(self.outcomes)])

    def consequences(self) -> tuple[set[tuple[str, str]], set[tuple[str, str]]]:
        """(catalogue name, kind) of the major changes of state (tips over, falls off, rolls): (those
        that happen; those that every reference states)."""
        def pairs(outcomes: list[Outcome]) -> set[tuple[str, str]]:
            return {(self.names[o.subject], o.kind) for o in outcomes if o.kind in MAJOR_STATES}
        return pairs(self.outcomes), pairs([self.outcomes[i] for i in required(self.outcomes)])

    def first_steps(self) -> dict[str, int]:
        """The first step of each kind as `predicted_kinds` names kinds ("knocks" is a "hit")."""
        first: dict[str, int] = {}
        for o in self.outcomes:
            kind = "hit" if o.kind == "knocks" else o.kind
            first[kind] = min(first.get(kind, o.step), o.step)
        return first

    def not_obstacles(self) -> set[str]:
        """The names of the episode's other instances: the destination, the hand, the forearm, the target."""
        return {name for i, name in self.names.items() if i < FIRST_OBSTACLE_ID}

    def _obstacles(self, outcomes: list[Outcome]) -> set[str]:
        return {self.names[i] for o in outcomes for i in (o.subject, o.object) if i >= FIRST_OBSTACLE_ID}


def grounded_counts(said: set | frozenset, truth: tuple[set, set]) -> np.ndarray:
    """(said and true, said, required and said, required) of one item: precision's and recall's
    numerators and denominators, ``truth`` being (what happened, what every reference states)."""
    happened, must = truth
    return np.array([len(said & happened), len(said), len(said & must), len(must)], np.int64)


def pooled_f1(counts: np.ndarray) -> float:
    """F1 of `grounded_counts` (one item's, or summed over items; expected counts may be fractions):
    precision against what happened, recall of what must be said; 1 when there was nothing to say
    and nothing was said."""
    right, said, found, must = (float(c) for c in counts)
    if said == 0 and must == 0:
        return 1.0
    precision, recall = right / said if said else 0.0, found / must if must else 1.0
    return 2 * precision * recall / (precision + recall) if precision + recall else 0.0


@dataclass(frozen=True)
class StatedFacts:
    """What a caption states, as the grounded scores read it (`stated_facts`): the obstacles it says
    take part in an outcome and the (catalogue name, major state) pairs it states, by catalogue name,
    and whether it states a contact."""

    obstacles: frozenset[str]
    consequences: frozenset[tuple[str, str]]
    contact: bool


def stated_facts(text: str, lang: str, not_obstacles: set[str]) -> StatedFacts:
    """The one reading of a caption that the grounded scores (`grounded_scores`) and the scores over
    rollouts (`bila_model.chance`) share: `involved_objects` less ``not_obstacles`` (the episode's
    destination, hand, forearm and target, `GroundTruth.not_obstacles`), `stated_consequences` of
    tips over / falls off / rolls, and whether `predicted_kinds` holds a contact (hit or lands on)."""
    return StatedFacts(frozenset(involved_objects(text, lang) - not_obstacles),
                       frozenset(c for c in stated_consequences(text, lang) if c[1] in MAJOR_STATES),
                       bool(predicted_kinds(text, lang) & COLLISION_KINDS))


ORDERED_KINDS = ("hit", "lands_on", *MAJOR_STATES)
"""The kinds whose order `grounded_scores`' ``order`` checks."""


def _order_pairs(text: str, lang: str, truth: GroundTruth) -> tuple[int, int]:
    """(concordant, comparable) pairs of the kinds a sentence states that happened: a pair is
    comparable when the two happened at different steps and are told at different places, and
    concordant when the one told first happened first."""
    told = kind_positions(text, lang)
    steps = truth.first_steps()
    kinds = [k for k in told if k in steps and k in ORDERED_KINDS]
    concordant = comparable = 0
    for n, a in enumerate(kinds):
        for b in kinds[n + 1:]:
            if steps[a] != steps[b] and told[a] != told[b]:
                comparable += 1
                concordant += (steps[a] < steps[b]) == (told[a] < told[b])
    return concordant, comparable


def grounded_scores(predictions: dict[str, str], episodes: dict[str, GroundTruth],
                    lang: str = "en") -> MetricResult:
    """What the predictions state, checked against what happened (percentages).

    The statements are read by the language's parser (`bila_sim.language.parse`): exactly for a
    sentence the grammar could have written, leniently for any other (then a state kind is taken
    as said of every object the sentence names, so a vague sentence pays in precision).

    * ``obstacle_p/r/f1``: the obstacles said to take part in an outcome (by catalogue name).
      Precision: the share of them that do (in any outcome); recall: the share of those every
      reference names (the `required` outcomes') that are said; both pooled over the items. So a
      caption that names every obstacle loses precision, one that names none recall, and the
      grammar's own sentences score 100.
    * ``consequence_p/r/f1``: (object, change of state) pairs, tips over / falls off / rolls,
      likewise (a constant "... and tip over" is wrong wherever the target does not tip over).
    * ``order``: of the pairs of stated kinds that happened at different steps, the share told in
      the order they happen (hit, lands on and the major states, by first step); ``None`` when no
      item has such a pair.
    * ``collision``: a contact is stated exactly when the episode collides (meaningful only on a
      split with safe episodes).
    * ``parsed``: the share of sentences the grammar could have written (read exactly).

    ``per_item`` holds each item's F1s (1 when there was nothing to say and nothing was said),
    order share (items with a comparable pair only), collision and parsed 0/1.
    """
    _check_inputs(predictions, episodes, "episode")
    per_item: dict[str, dict[str, float]] = {k: {} for k in ("obstacle_f1", "consequence_f1", "order",
                                                               "collision", "parsed")}
    pooled = {"obstacle": np.zeros(4, np.int64), "consequence": np.zeros(4, np.int64),
              "order": np.zeros(2, np.int64)}
    for key, text in predictions.items():
        truth = episodes[key]
        facts = stated_facts(text, lang, truth.not_obstacles())
        for name, said, true in (("obstacle", facts.obstacles, truth.touched_obstacles()),
                                 ("consequence", facts.consequences, truth.consequences())):
            counts = grounded_counts(said, true)
            pooled[name] += counts
            per_item[f"{name}_f1"][key] = pooled_f1(counts)
        concordant, comparable = _order_pairs(text, lang, truth)
        pooled["order"] += (concordant, comparable)
        if comparable:
            per_item["order"][key] = concordant / comparable
        per_item["collision"][key] = float(facts.contact == truth.collision)
        per_item["parsed"][key] = float(parses(text, lang))
    corpus: dict[str, float | None] = {}
    for name in ("obstacle", "consequence"):
        right, said_n, found, must = (int(v) for v in pooled[name])
        corpus[f"{name}_p"] = 100 * right / said_n if said_n else None
        corpus[f"{name}_r"] = 100 * found / must if must else None
        corpus[f"{name}_f1"] = 100 * pooled_f1(pooled[name]) if predictions else None
    concordant, comparable = (int(v) for v in pooled["order"])
    corpus["order"] = 100 * concordant / comparable if comparable else None
    for name in ("collision", "parsed"):
        corpus[name] = 100 * sum(per_item[name].values()) / len(per_item[name]) if per_item[name] else None
    return MetricResult({k: corpus[k] for k in GROUNDED_METRICS}, per_item)
