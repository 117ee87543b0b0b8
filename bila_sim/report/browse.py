"""Browsing a dataset: the static site of ``bila-sim browse``.

`browse` reads a dataset (and, optionally, captioner run folders), renders a
clip of every chosen episode (`bila_sim.report.clips.render_clips`: on demand,
the dataset stores no video; clips are kept in the site's ``clips/`` folder and
reused while the dataset is the same) and, where rerun-sdk is installed, a Rerun
recording of it from the same replay (``rerun/K.rrd``), works out what each caption states and
where (the phrase and name spans the site highlights), and hands the episodes
to `bila_sim.report.site.SiteWriter`. What a run folder must hold is in
docs/browse.md and is read through `bila_sim.data.run_outputs`: the predictions
and metrics of ``bila-model evaluate``, and for p(collision), the attention maps
and the error categories the files of ``python -m bila_model.experiments.outputs``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import re
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from bila_sim.data.foresee import foresee, foresee_counts
from bila_sim.data.run_outputs import (
    cam_path,
    categories_path,
    evaluation_names,
    evaluation_split,
    metrics_path,
    predictions_path,
    read_cam,
    read_categories,
    read_metrics,
    read_predictions,
    read_run_config,
)
from bila_sim.data.shards import DatasetDir, ShardReader
from bila_sim.errors import BilaError, ConfigError, UnknownNameError
from bila_sim.facts import STATES
from bila_sim.language import display_name, outcome_phrases
from bila_sim.language import get as get_language
from bila_sim.report.clips import render_clips
from bila_sim.report.rerun import rerun_unavailable
from bila_sim.report.site import SiteWriter, slug
from bila_sim.report.views import CaptionView, EpisodeView, Evaluation, ModelOutput, SiteSummary, distinct_labels

OBJECT_ROLES = ("target", "obstacle", "hand", "forearm")
"""Instances whose names a caption's highlights mark."""


# ---- what a caption states, and where --------------------------------------------------------


def _shown_kind(kinds: Iterable[str]) -> str:
    """The kind a phrase's highlight shows: its change of state if it has one ("knock over": tips_over)."""
    kinds = set(kinds)
    for kind in (*STATES, "lands_on", "hit", "safe"):
        if kind in kinds:
            return kind
    return sorted(kinds)[0]


def _blank(text: str, match: re.Match) -> str:
    return text[:match.start()] + "#" * (match.end() - match.start()) + text[match.end():]


def caption_spans(text: str, lang: str, objects: Iterable[str]) -> tuple[tuple[int, int, str], ...]:
    """Where ``text`` states an outcome (phrase spans, classed by the kind they state, read with the
    grammar's own patterns as `bila_sim.language.predicted_kinds` does) and names one of ``objects``
    (catalogue names; class ``"object"``)."""
    language = get_language(lang)
    spans: list[tuple[int, int, str]] = []
    folded = language.fold(text)
    if len(folded) != len(text):  # folding changed a length (a rare letter): match the text as written
        folded = text
    rest = folded
    for pattern, kinds in outcome_phrases(lang):
        for match in list(pattern.finditer(rest)):
            if match.end() > match.start():
                spans.append((match.start(), match.end(), _shown_kind(kinds)))
                rest = _blank(rest, match)
    rest = folded
    shown = {}
    for name in set(objects):
        try:
            shown[name] = display_name(name, lang)
        except UnknownNameError:
            continue
    for name in sorted(shown, key=lambda n: -len(shown[n])):
        pattern = re.compile(language.name_pattern(shown[name]))
        for match in list(pattern.finditer(rest)):
            spans.append((match.start(), match.end(), "object"))
            rest = _blank(rest, match)
    return tuple(sorted(spans))


def _display_names(instances) -> dict[int, str]:
    """Display names of the instances, told apart by id where two share one (`distinct_labels`)."""
    out = {}
    for inst in instances:
        try:
            out[inst.id] = display_name(inst.name, "en")
        except UnknownNameError:
            out[inst.id] = inst.name
    return distinct_labels(out)


# ---- run folders -----------------------------------------------------------------------------


@dataclass
class RunEvaluation:
    """One evaluation of a captioner run, as its files hold it, keyed by episode index."""

    evaluation: Evaluation
    split: str
    lang: str
    predictions: dict[int, str]
    references: dict[int, list[str]]
    scores: dict[int, dict[str, float]] = field(default_factory=dict)
    cam: dict[int, tuple[float, np.ndarray]] = field(default_factory=dict)
    categories: dict[int, tuple[str, str]] = field(default_factory=dict)


def read_run(run: str | Path, taken: set[str] | None = None) -> list[RunEvaluation]:
    """Every evaluation in captioner run folder ``run`` (`bila_sim.data.run_outputs`): its predictions with
    their metrics (per-episode scores) and, where present, the CAM outputs of its split (p(collision) and
    attention maps) and its error categories. ``taken`` holds the evaluation ids already used in the site
    (new ones are added)."""
    run = Path(run)
    config = read_run_config(run)
    if config.get("kind") != "captioner":
        raise BilaError(f"--run {run} is a {config.get('kind')!r} run; give a captioner run (it names its CAM)")
    lang, method = config.get("lang", "en"), config.get("method", "?")
    taken = taken if taken is not None else set()
    out = []
    for name in evaluation_names(run):
        split = evaluation_split(name)
        rows = read_predictions(run, name)
        predictions = {r.episode: r.prediction for r in rows}
        references = {r.episode: r.references for r in rows}
        notes = []
        scores: dict[int, dict[str, float]] = {}
        corpus: dict[str, float] = {}
        metrics = read_metrics(run, name)
        if metrics is not None:
            for metric, values in metrics.per_item.items():
                for k, v in values.items():
                    scores.setdefault(k, {})[metric] = v if v is not None else float("nan")
            corpus = {k: float(v) for k, v in metrics.corpus.items()
                      if isinstance(v, (int, float)) and k != "episodes" and not isinstance(v, bool)}
        else:
            notes.append(f"no {metrics_path(run, name).name}: no per-episode scores (re-run `bila-model evaluate`)")
        cam_rows = read_cam(run, split)
        cam = {e.episode: (e.p_collision, np.asarray(e.attention, np.float32)) for e in cam_rows or ()}
        if cam_rows is None:
            notes.append(f"no {cam_path(run, split).name}: no p(collision) or attention (write it with "
                         f"`python -m bila_model.experiments.outputs --run {run} --split {split}`)")
        category_rows = read_categories(run, name)
        categories = {e.episode: (e.category, e.reason) for e in category_rows or ()}
        if category_rows is None:
            notes.append(f"no {categories_path(run, name).name}: no error categories (written by "
                         "`python -m bila_model.experiments.outputs` when the evaluation exists)")
        ident = base = slug(f"{run.name}-{name}")
        n = 2
        while ident in taken:
            ident, n = f"{base}-{n}", n + 1
        taken.add(ident)
        evaluation = Evaluation(ident, f"{run.name} ({name})", str(run), name, method, lang, corpus, tuple(notes))
        out.append(RunEvaluation(evaluation, split, lang, predictions, references, scores, cam, categories))
    if not out:
        raise BilaError(f"--run {run} has no {predictions_path(run, '*').name}: evaluate it first "
                        f"(`bila-model evaluate --run {run}`)")
    return out


# ---- the site --------------------------------------------------------------------------------


@dataclass(frozen=True)
class BrowseSummary:
    site: SiteSummary
    clips_rendered: int
    clips_reused: int
    seconds: float
    warnings: tuple[str, ...] = ()
    foreseen: int = 0
    """Episode pages with counterfactual placements (``--foresee``)."""
    recordings: int = 0
    """Episode pages that link a Rerun recording (made with their clip)."""
    no_recordings: str | None = None
    """Why clips were made without recordings (rerun-sdk is missing or switched off), or None."""

    def lines(self) -> list[str]:
        s = self.site
        clips = (f"{self.clips_rendered + self.clips_reused} clips ({self.clips_rendered} rendered, "
                 f"{self.clips_reused} reused)")
        if self.recordings or self.no_recordings:
            clips += (f", {self.recordings} Rerun recordings" if self.recordings
                      else f", no Rerun recordings ({self.no_recordings})")
        if self.foreseen:
            clips += f", {self.foreseen} pages with counterfactual placements"
        return [*(f"warning: {w}" for w in self.warnings),
                f"wrote {s.out}: {s.episodes} episode pages, {clips}, {s.evaluations} model evaluations, "
                f"{s.files} files, {s.bytes / 1e6:.1f} MB in {self.seconds:.0f} s; open {s.out / 'index.html'} "
                f"or serve it: python -m http.server -d {s.out}"]


def _select(data: DatasetDir, split: str | None, limit: int | None) -> list[int]:
    """Accepted episode indices in order, within ``split`` ("NAME" or "NAME/PART") and the first ``limit``."""
    indices = []
    for shard in data.manifest["shards"]:
        with ShardReader(data.path / shard["file"]) as reader:
            indices += [int(k) for k in reader.column("index")]
    indices.sort()
    if split:
        chosen = data.select(split)
        indices = [k for k in indices if k in chosen]
    if limit is not None:
        if limit < 1:
            raise ConfigError(f"--limit {limit}: give at least 1")
        indices = indices[:limit]
    if not indices:
        raise ConfigError(f"no episodes of {data.path} are chosen (split {split!r}, limit {limit})")
    return indices


def _check_references(data: DatasetDir, evaluations: list[RunEvaluation]) -> list[str]:
    """Drop (from ``evaluations``) those whose references are not this dataset's captions; say why."""
    wanted = {k for ev in evaluations for k in ev.references}
    texts: dict[int, dict[str, list[str]]] = {}
    for shard in data.manifest["shards"]:
        with ShardReader(data.path / shard["file"]) as reader:
            for row, k in enumerate(int(x) for x in reader.column("index")):
                if k in wanted:
                    table = reader.table("captions", row)
                    by_lang: dict[str, list[str]] = {}
                    for lang, text in zip(table["lang"], table["text"], strict=True):
                        by_lang.setdefault(lang, []).append(text)
                    texts[k] = by_lang
    warnings = []
    for ev in list(evaluations):
        bad = next((k for k in sorted(ev.references) if k not in texts
                    or (ev.references[k] and texts[k].get(ev.lang, []) != ev.references[k])), None)
        if bad is not None:
            evaluations.remove(ev)
            why = "is not in it" if bad not in texts else "has other captions there"
            warnings.append(f"{ev.evaluation.label} left out: its episode {bad} {why}; the run was evaluated "
                            f"on another dataset than {data.path}")
    return warnings


def browse(data_dir: str | Path, out: str | Path, runs: Sequence[str | Path] = (), split: str | None = None,
           limit: int | None = None, clips: bool = True, workers: int = 1, progress: bool = True,
           foresee_candidates: int | None = None, foresee_rollouts: int | None = None) -> BrowseSummary:
    """Write the static site of the dataset in ``data_dir`` (and of the captioner ``runs``) into ``out``; with
    ``foresee_candidates``, each page also shows that many candidate placements simulated ``foresee_rollouts``
    times each (`bila_sim.data.foresee.foresee`; default: the dataset's ``futures.rollouts``)."""
    start = time.perf_counter()
    data = DatasetDir(data_dir)
    out = Path(out)
    if not out.parent.is_dir():
        raise BilaError(f"cannot write the site into {out}: folder {out.parent} does not exist; create it first")
    indices = _select(data, split, limit)
    if foresee_candidates is not None:
        foresee_candidates, foresee_rollouts = foresee_counts(data, foresee_candidates, foresee_rollouts)
    taken: set[str] = set()
    evaluations = [ev for run in runs for ev in read_run(run, taken)]
    warnings = _check_references(data, evaluations)
    chosen = set(indices)
    for ev in evaluations:
        outside = len(set(ev.predictions) - chosen)
        if outside:
            notes = (*ev.evaluation.notes, f"{outside} of its {len(ev.predictions)} episodes are not in this site "
                                           "(see --split, --limit)")
            ev.evaluation = dataclasses.replace(ev.evaluation, notes=notes)
    splits = data.splits()
    member: dict[int, list[str]] = {}
    for name, parts in splits.items():
        for part, ks in parts.items():
            for k in ks:
                member.setdefault(int(k), []).append(f"{name}/{part}")
    writer = SiteWriter(out, f"bila dataset {data.path.name}",
                        indices, [ev.evaluation for ev in evaluations],
                        [f"{len(indices)} episodes of {data.path} (seed {data.seed}; "
                         f"{data.manifest.get('episodes', '?')} in the dataset)", *warnings])
    agrees: dict[int, bool] = {}
    rendered, recorded, no_recordings = 0, frozenset(), rerun_unavailable() if clips else None
    if clips:
        made = render_clips(data.path, indices, out / "clips", workers, progress=progress,
                            recordings=None if no_recordings else out / "rerun")
        agrees, rendered, recorded = made.agrees, made.rendered, made.recordings
    desc = "simulating candidates, writing pages" if foresee_candidates else "writing pages"
    bar = tqdm(total=len(indices), unit="page", desc=desc, disable=not progress)
    for shard in data.manifest["shards"]:
        with (ShardReader(data.path / shard["file"]) as reader,
              data.futures_reader(shard["file"]) or contextlib.nullcontext() as futures):
            for row, k in enumerate(int(x) for x in reader.column("index")):
                if k not in chosen:
                    continue
                record = reader.record(row)
                if futures is not None:
                    stored = futures.episode(row)
                    record = dataclasses.replace(record, futures=stored if stored.rollouts else None)
                foresight = (foresee(data.path, k, foresee_candidates, foresee_rollouts, progress=False)
                             if foresee_candidates else None)
                objects = [i.name for i in record.instances if i.role in OBJECT_ROLES]
                captions = tuple(CaptionView(c.lang, c.text, tuple(c.stated), caption_spans(c.text, c.lang, objects))
                                 for c in record.captions)
                outputs = []
                for ev in evaluations:
                    if k not in ev.predictions and k not in ev.cam:
                        continue
                    text = ev.predictions.get(k)
                    caption = CaptionView(ev.lang, text, (), caption_spans(text, ev.lang, objects)) if text else None
                    p, attention = ev.cam.get(k, (None, None))
                    category, reason = ev.categories.get(k, (None, None))
                    outputs.append(ModelOutput(ev.evaluation.id, caption, p, attention, ev.scores.get(k, {}),
                                               category, reason))
                writer.episode(EpisodeView(record, tuple(member.get(k, [])), _display_names(record.instances),
                                           captions, f"{k}.webm" if clips else None,
                                           f"{k}.rrd" if k in recorded else None, agrees.get(k), tuple(outputs),
                                           foresight))
                bar.update(1)
    bar.close()
    site = writer.finish()
    if not clips:
        rendered = 0
    differ = sorted(k for k, ok in agrees.items() if not ok)
    if differ:
        warnings.append(f"the replays of episodes {differ[:5]} differ from their records (see `bila-sim replay`)")
    return BrowseSummary(site, rendered, len(agrees) - rendered if clips else 0, time.perf_counter() - start,
                         tuple(warnings), len(indices) if foresee_candidates else 0, len(recorded), no_recordings)


__all__ = ["BrowseSummary", "RunEvaluation", "browse", "caption_spans", "read_run"]
