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

Grounded accuracies (`grounded_scores`)
---------------------------------------
Every reference caption is generated from the episode's outcome list, so a
prediction can be checked against what happened rather than against other
sentences: ``object`` (collision episodes: is the obstacle of the primary
interaction named), ``outcome`` (is the set of major consequences, tips over /
falls off / rolls, exactly the true one) and ``collision`` (does it say that
a collision happens exactly when one does). The statements are recognised with
the language's parser (`bila_sim.language.parse`), which reads the grammar's own phrase
lists, so they read the captions' language, not a paraphrase of it.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from types import TracebackType

from pycocoevalcap.bleu.bleu import Bleu
from pycocoevalcap.cider.cider import Cider
from pycocoevalcap.meteor.meteor import Meteor
from pycocoevalcap.rouge.rouge import Rouge
from pycocoevalcap.tokenizer import ptbtokenizer
from pycocoevalcap.tokenizer.ptbtokenizer import PTBTokenizer

from bila_sim.errors import ConfigError, MissingDependencyError
from bila_sim.facts import COLLISION_KINDS, STATES, Outcome
from bila_sim.language import (
    LANGS,
    MAJOR,
    japanese_tokens,
    mentioned_objects,
    predicted_kinds,
    primary_object,
    required,
)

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


def tokenize_ja(text: str) -> str:
    """Space-joined SudachiPy mode C tokens, punctuation and spaces dropped (the models' tokenizer)."""
    return " ".join(japanese_tokens(text))


def _tokenized(predictions: Mapping[str, str], references: Mapping[str, Sequence[str]],
               lang: str) -> tuple[dict[str, list[str]], dict[str, list[str]]]:
    """(res, gts) in pycocoevalcap's shape: key -> [tokenised prediction], key -> tokenised references.

    English predictions and references go through one PTB tokenizer call (one JVM start, not
    two); it tokenises line by line, so the tokens are those of two separate calls.
    """
    sentences = {(key, 0): text for key, text in predictions.items()}
    sentences |= {(key, k + 1): ref for key, refs in references.items() for k, ref in enumerate(refs)}
    tokens = _ptb_tokenize(sentences) if lang == "en" else {k: tokenize_ja(s) for k, s in sentences.items()}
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
        if lang not in LANGS:
            raise ConfigError(f"unknown language {lang!r}; use one of {', '.join(LANGS)}")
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


# ---- grounded accuracies --------------------------------------------------------------------


@dataclass(frozen=True)
class GroundTruth:
    """What happened in one episode: its outcomes, the catalogue name of every instance id
    (hand and forearm as "hand" and "forearm") and whether it collided."""

    outcomes: list[Outcome]
    names: dict[int, str]
    collision: bool


def grounded_scores(predictions: dict[str, str], episodes: dict[str, GroundTruth],
                    lang: str = "en") -> MetricResult:
    """Accuracies (percentages) of what the predictions state, checked against the outcomes.

    ``object``: over collision episodes, the primary obstacle is named
    (`mentioned_objects`); ``None`` without collision episodes. ``outcome``:
    the major consequences stated (tips over, falls off, rolls, of anything)
    include every one that each reference states (`required`: those that befall
    the primary interaction's objects first) and none that does not happen.
    ``collision``: a contact is stated exactly
    when the episode collides. ``per_item`` holds each item's 0/1.
    """
    _check_inputs(predictions, episodes, "episode")
    per_item: dict[str, dict[str, float]] = {"object": {}, "outcome": {}, "collision": {}}
    for key, text in predictions.items():
        truth = episodes[key]
        kinds = predicted_kinds(text, lang)
        if truth.collision:
            named = primary_object(truth.outcomes, truth.names) in mentioned_objects(text, lang)
            per_item["object"][key] = float(named)
        happened = {o.kind for o in truth.outcomes} & set(MAJOR_STATES)
        must = {truth.outcomes[i].kind for i in required(truth.outcomes)} & set(MAJOR_STATES)
        per_item["outcome"][key] = float(must <= kinds & set(MAJOR_STATES) <= happened)
        per_item["collision"][key] = float(bool(kinds & COLLISION_KINDS) == truth.collision)
    corpus = {metric: 100 * sum(items.values()) / len(items) if items else None
              for metric, items in per_item.items()}
    return MetricResult(corpus, per_item)
