"""Browsing a dataset: the static site of ``bila-sim browse`` and the clips of ``bila-sim show --video``.

`browse` reads a dataset (and, optionally, captioner run folders), renders a
clip of every chosen episode by re-simulating its stored plan (on demand: the
dataset stores no video; clips are kept in the site's ``clips/`` folder and
reused while the dataset is the same), works out what each caption states and
where (the phrase and name spans the site highlights), and hands the episodes
to `bila_sim.viz.browse.SiteWriter`. What a run folder must hold is in
docs/browse.md: the ``predictions-NAME.json`` and ``metrics-NAME.json`` of
``bila-model evaluate``, and for p(collision), the attention maps and the error
categories the files of ``python -m bila_model.experiments.outputs``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import multiprocessing as mp
import re
import sys
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from bila_sim.data.replay import ReplayReport, replay_frames
from bila_sim.data.shards import DatasetDir, ShardReader
from bila_sim.errors import BilaError, ConfigError, UnknownNameError
from bila_sim.facts import STATES
from bila_sim.language import LANGS, display_name
from bila_sim.language.parse import outcome_phrases
from bila_sim.viz.browse import CaptionView, EpisodeView, Evaluation, ModelOutput, SiteSummary, SiteWriter, slug
from bila_sim.viz.clips import FPS, SPEED, ClipInfo, clip_steps, episode_frames, require_av, write_video
from bila_sim.world import render

CLIP_FORMAT = 1
"""Bumped when clips change, so that a site's cached clips are made again."""
OBJECT_ROLES = ("target", "obstacle", "hand", "forearm")
"""Instances whose names a caption's highlights mark."""


# ---- clips -----------------------------------------------------------------------------------


def episode_clip(data_dir: str | Path, index: int, out: str | Path, fps: int = FPS,
                 speed: float = SPEED) -> tuple[ClipInfo, ReplayReport]:
    """Re-simulate stored episode ``index`` and write its clip to ``out`` (``.webm`` or ``.mp4``)."""
    require_av()  # before the replay, not after it
    record = DatasetDir(data_dir).record(index)
    steps = clip_steps(record.steps, fps, speed)
    report, frames = replay_frames(data_dir, index, steps)
    return write_video(episode_frames(record, frames, steps), out, fps), report


def _clip_job(job: tuple[str, int, str, int, float, dict]) -> tuple[int, bool]:
    data_dir, index, out, fps, speed, meta = job
    _, report = episode_clip(data_dir, index, out, fps, speed)
    Path(out).with_suffix(".json").write_text(json.dumps({**meta, "agrees": report.agrees}), encoding="utf-8")
    return index, report.agrees


def _dataset_key(data: DatasetDir) -> str:
    return hashlib.sha256(json.dumps([s["sha256"] for s in data.manifest["shards"]]).encode()).hexdigest()[:16]


def render_clips(data_dir: str | Path, indices: Sequence[int], folder: Path, workers: int = 1, fps: int = FPS,
                 speed: float = SPEED, progress: bool = True) -> tuple[dict[int, bool], int]:
    """Clips ``folder/K.webm`` of episodes ``indices``, reusing the ones made from this dataset with these
    settings; returns whether each replay agreed with the record, and how many clips were rendered now."""
    data = DatasetDir(data_dir)
    meta = {"format": CLIP_FORMAT, "dataset": _dataset_key(data), "fps": fps, "speed": speed}
    agrees: dict[int, bool] = {}
    jobs = []
    for k in indices:
        clip, side = folder / f"{k}.webm", folder / f"{k}.json"
        try:
            known = json.loads(side.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            known = {}
        if clip.exists() and {key: known.get(key) for key in meta} == meta:
            agrees[k] = bool(known.get("agrees"))
        else:
            jobs.append((str(data.path), int(k), str(clip), fps, speed, meta))
    if jobs:
        require_av()
    bar = tqdm(total=len(jobs), unit="clip", desc="rendering clips", disable=not progress or not jobs)
    if workers <= 1 or len(jobs) <= 1:
        for job in jobs:
            k, ok = _clip_job(job)
            agrees[k] = ok
            bar.update(1)
    else:
        # As in generation: fork is fastest, but not once this process holds a GL context.
        fork = sys.platform.startswith("linux") and not render.has_gl_context()
        with mp.get_context("fork" if fork else "spawn").Pool(min(workers, len(jobs))) as pool:
            for k, ok in pool.imap_unordered(_clip_job, jobs):
                agrees[k] = ok
                bar.update(1)
    bar.close()
    return agrees, len(jobs)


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
    if lang not in LANGS:
        raise ConfigError(f"unknown caption language {lang!r}; use one of {', '.join(LANGS)}")
    spans: list[tuple[int, int, str]] = []
    folded = text.lower() if lang == "en" else text
    if len(folded) != len(text):  # lower() changed a length (a rare letter): match the text as written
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
        if lang == "en":
            pattern = re.compile(r"(?<![a-z'])" + re.escape(shown[name].lower()) + r"(?:e?s)?(?![a-z])")
        else:
            pattern = re.compile(re.escape(shown[name]))
        for match in list(pattern.finditer(rest)):
            spans.append((match.start(), match.end(), "object"))
            rest = _blank(rest, match)
    return tuple(sorted(spans))


def _display_names(instances) -> dict[int, str]:
    out = {}
    for inst in instances:
        try:
            out[inst.id] = display_name(inst.name, "en")
        except UnknownNameError:
            out[inst.id] = inst.name
    return out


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


def _read_json(path: Path):
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as error:
        raise BilaError(f"{path} is unreadable ({error}); write it again") from None


def read_run(run: str | Path, taken: set[str] | None = None) -> list[RunEvaluation]:
    """Every evaluation in captioner run folder ``run``: ``predictions-NAME.json`` with its
    ``metrics-NAME.json`` (per-episode scores) and, where present, ``cam-SPLIT.json`` (p(collision) and
    attention maps) and ``categories-NAME.json`` (error categories). ``taken`` holds the evaluation ids
    already used in the site (new ones are added)."""
    run = Path(run)
    config_path = run / "config.json"
    if not config_path.exists():
        raise BilaError(f"--run {run}: not a run folder (no config.json); give a trained captioner run")
    config = _read_json(config_path)
    if config.get("kind") != "captioner":
        raise BilaError(f"--run {run} is a {config.get('kind')!r} run; give a captioner run (it names its CAM)")
    lang, method = config.get("lang", "en"), config.get("method", "?")
    taken = taken if taken is not None else set()
    out = []
    for path in sorted(run.glob("predictions-*.json")):
        name = path.stem[len("predictions-"):]
        split = name.split("-")[0]
        rows = _read_json(path)
        try:
            predictions = {int(r["episode"]): str(r["prediction"]) for r in rows}
            references = {int(r["episode"]): list(r.get("references", [])) for r in rows}
        except (TypeError, KeyError, ValueError):
            raise BilaError(f"{path}: not a predictions file of `bila-model evaluate` "
                            "(rows of episode, prediction, references)") from None
        notes = []
        scores: dict[int, dict[str, float]] = {}
        corpus: dict[str, float] = {}
        metrics_path = run / f"metrics-{name}.json"
        if metrics_path.exists():
            metrics = _read_json(metrics_path)
            for metric, values in metrics.get("per_item", {}).items():
                for k, v in values.items():
                    scores.setdefault(int(k), {})[metric] = float(v) if v is not None else float("nan")
            corpus = {k: float(v) for k, v in metrics.items() if isinstance(v, (int, float)) and k != "episodes"
                      and not isinstance(v, bool)}
        else:
            notes.append(f"no {metrics_path.name}: no per-episode scores (re-run `bila-model evaluate`)")
        cam: dict[int, tuple[float, np.ndarray]] = {}
        cam_path = run / f"cam-{split}.json"
        if cam_path.exists():
            for e in _read_json(cam_path).get("episodes", []):
                cam[int(e["episode"])] = (float(e["p_collision"]), np.asarray(e["attention"], np.float32))
        else:
            notes.append(f"no {cam_path.name}: no p(collision) or attention (write it with "
                         f"`python -m bila_model.experiments.outputs --run {run} --split {split}`)")
        categories: dict[int, tuple[str, str]] = {}
        category_path = run / f"categories-{name}.json"
        if category_path.exists():
            for e in _read_json(category_path).get("episodes", []):
                categories[int(e["episode"])] = (str(e["category"]), str(e.get("reason", "")))
        else:
            notes.append(f"no {category_path.name}: no error categories (written by "
                         "`python -m bila_model.experiments.outputs` when the evaluation exists)")
        ident = base = slug(f"{run.name}-{name}")
        n = 2
        while ident in taken:
            ident, n = f"{base}-{n}", n + 1
        taken.add(ident)
        evaluation = Evaluation(ident, f"{run.name} ({name})", str(run), name, method, lang, corpus, tuple(notes))
        out.append(RunEvaluation(evaluation, split, lang, predictions, references, scores, cam, categories))
    if not out:
        raise BilaError(f"--run {run} has no predictions-*.json: evaluate it first (`bila-model evaluate --run {run}`)")
    return out


# ---- the site --------------------------------------------------------------------------------


@dataclass(frozen=True)
class BrowseSummary:
    site: SiteSummary
    clips_rendered: int
    clips_reused: int
    seconds: float
    warnings: tuple[str, ...] = ()

    def lines(self) -> list[str]:
        s = self.site
        clips = (f"{self.clips_rendered + self.clips_reused} clips ({self.clips_rendered} rendered, "
                 f"{self.clips_reused} reused)")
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
        name, _, part = split.partition("/")
        splits = data.splits()
        if name not in splits or (part and part not in splits[name]):
            valid = [f"{n}/{p}" for n, parts in splits.items() for p in parts]
            raise ConfigError(f"--split {split!r} is not a split of {data.path}; use one of: "
                              f"{', '.join([*splits, *valid])}")
        chosen = {int(k) for p, ks in splits[name].items() if not part or p == part for k in ks}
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
           limit: int | None = None, clips: bool = True, workers: int = 1, progress: bool = True) -> BrowseSummary:
    """Write the static site of the dataset in ``data_dir`` (and of the captioner ``runs``) into ``out``."""
    start = time.perf_counter()
    data = DatasetDir(data_dir)
    out = Path(out)
    if not out.parent.is_dir():
        raise BilaError(f"cannot write the site into {out}: folder {out.parent} does not exist; create it first")
    indices = _select(data, split, limit)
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
    rendered = 0
    if clips:
        agrees, rendered = render_clips(data.path, indices, out / "clips", workers, progress=progress)
    bar = tqdm(total=len(indices), unit="page", desc="writing pages", disable=not progress)
    for shard in data.manifest["shards"]:
        with ShardReader(data.path / shard["file"]) as reader:
            for row, k in enumerate(int(x) for x in reader.column("index")):
                if k not in chosen:
                    continue
                record = reader.record(row)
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
                                           captions, f"{k}.webm" if clips else None, agrees.get(k), tuple(outputs)))
                bar.update(1)
    bar.close()
    site = writer.finish()
    if not clips:
        rendered = 0
    differ = sorted(k for k, ok in agrees.items() if not ok)
    if differ:
        warnings.append(f"the replays of episodes {differ[:5]} differ from their records (see `bila-sim replay`)")
    return BrowseSummary(site, rendered, len(agrees) - rendered if clips else 0, time.perf_counter() - start,
                         tuple(warnings))


__all__ = ["BrowseSummary", "RunEvaluation", "browse", "caption_spans", "episode_clip", "read_run",
           "render_clips"]
