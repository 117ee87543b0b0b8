"""The static site of ``bila-sim browse``: an index of episodes with filters, a page per episode,
and a page per model evaluation that ranks the episodes by score, worst first.

This module only writes: it receives the episodes (`EpisodeView`: a stored
`bila_sim.data.EpisodeRecord` plus what the reader worked out about it) and
the model evaluations (`Evaluation`) from `bila_sim.report.browse`, which
reads the dataset and the run folders. The site needs no server (open
``index.html``, or serve the folder with any static file server). Its style
sheet and script are package files (``bila_sim/report/static``); the
outcome kinds' colours are written into the style sheet from
`bila_sim.viz.colours.OUTCOME_COLOURS`, so that a kind has its colour in one place.

Every text that comes from the data (names, captions, predictions, reasons)
is escaped with `html.escape`; the index's data travels as JSON in a
``<script type="application/json">`` block with ``<``, ``>`` and ``&`` written
as ``\\u003c`` and so on, and the scripts only ever set ``textContent``, so a
caption that reads ``<script>`` shows as text.
"""

from __future__ import annotations

import html
import json
import re
import shutil
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from string import Template

import cv2
import numpy as np

from bila_sim.data.shards import EpisodeRecord
from bila_sim.errors import BilaError
from bila_sim.facts import OUTCOME_VERBS
from bila_sim.language import codes
from bila_sim.language import get as get_language
from bila_sim.report.foresight import RISK_MAP, foresight_section, futures_section, risk_map
from bila_sim.report.views import CaptionView, EpisodeView, Evaluation, SiteSummary
from bila_sim.viz.colours import OUTCOME_COLOURS, colorize_depth, colorize_segmentation, palette
from bila_sim.viz.fonts import japanese_font_file
from bila_sim.world.physics import TIMESTEP

SCORE_ORDER = ("CIDEr-D", "BLEU-4", "METEOR", "ROUGE-L", "grounded_obstacle_f1", "grounded_consequence_f1",
               "grounded_order", "grounded_collision")
"""Per-episode scores in the order the pages show them (others follow, sorted)."""
RANK_BY = "CIDEr-D"
"""The score the ranking pages sort by (ascending: worst first), when an evaluation has it."""
ROOT_WIDTH, RULES_WIDTH = 110, 120
"""The columns the style sheet's written-in lines are folded at: its ``:root`` variables and its
``.k-KIND`` rules, as the sheet was first laid out (so the sheet of a site keeps its bytes)."""


# ---- the package's style sheet and script ----------------------------------------------------


def _static(name: str) -> str:
    return resources.files("bila_sim.report").joinpath("static", name).read_text(encoding="utf-8")


def _fold(pieces: Sequence[str], width: int, indent: str = "") -> str:
    """``pieces`` joined by spaces into lines of at most ``width`` characters, continuations after ``indent``."""
    lines = [pieces[0]]
    for piece in pieces[1:]:
        if len(lines[-1]) + 1 + len(piece) <= width:
            lines[-1] += " " + piece
        else:
            lines.append(indent + piece)
    return "\n".join(lines)


def style_sheet() -> str:
    """``static/site.css`` with every outcome kind's colour written in: a ``--KIND`` variable in its
    ``:root`` rule (the sheet's first line) and a ``.k-KIND`` class that highlights a phrase with it."""
    variables = " ".join(f"--{kind}: {colour};" for kind, colour in OUTCOME_COLOURS.items())
    classes = [f".k-{kind} {{ background: var(--{kind}); }}" for kind in OUTCOME_COLOURS]
    sheet = Template(_static("site.css")).substitute(outcome_variables=variables,
                                                     outcome_classes=_fold(classes, RULES_WIDTH))
    root, rest = sheet.split("\n", 1)
    return _fold(re.split(r"(?<=;) ", root), ROOT_WIDTH, "  ") + "\n" + rest


# ---- small helpers ---------------------------------------------------------------------------


def esc(value: object) -> str:
    """Text (or a number) as HTML text or a double-quoted attribute value."""
    return html.escape(str(value), quote=True)


def script_json(value: object) -> str:
    """``value`` as JSON that can stand inside a ``<script>`` element: no ``<``, ``>`` or ``&`` in it, so
    neither ``</script>`` nor ``<!--`` in a caption can end or change the element."""
    text = json.dumps(value, ensure_ascii=False, separators=(",", ":"), allow_nan=False)
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def slug(text: str) -> str:
    """A file-name-safe form of ``text``."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", text).strip("-.") or "run"


def highlighted(caption: CaptionView) -> str:
    """The sentence as HTML, with each highlighted range in a ``<span>`` of its classes."""
    text = caption.text
    classes: list[set[str]] = [set() for _ in text]
    for start, end, cls in caption.spans:
        for i in range(max(start, 0), min(end, len(text))):
            classes[i].add("obj" if cls == "object" else f"k-{cls}")
    out, i = [], 0
    while i < len(text):
        j = i
        while j < len(text) and classes[j] == classes[i]:
            j += 1
        piece = esc(text[i:j])
        names = " ".join(sorted(classes[i]))
        out.append(f'<span class="{names}">{piece}</span>' if names else piece)
        i = j
    return "".join(out)


def outcome_label(record: EpisodeRecord, index: int, names: dict[int, str]) -> str:
    o = record.outcomes[index]
    subject = names.get(o.subject, str(o.subject))
    text = f"{subject} {OUTCOME_VERBS.get(o.kind, o.kind)}"
    return text + (f" {names.get(o.object, str(o.object))}" if o.object >= 0 else "")


def heat_overlay(rgb: np.ndarray, attention: np.ndarray) -> np.ndarray:
    """``attention`` (any size), scaled to its maximum, as a heat map over ``rgb`` (the overlay of
    ``bila-model caption``)."""
    h, w = rgb.shape[:2]
    heat = cv2.resize(np.asarray(attention, np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
    heat = (np.clip(heat / max(float(heat.max()), 1e-6), 0, 1) * 255).astype(np.uint8)
    colour = cv2.applyColorMap(heat, cv2.COLORMAP_JET)[..., ::-1]
    return (0.55 * rgb + 0.45 * colour).astype(np.uint8)


def placement_overlay(record: EpisodeRecord) -> np.ndarray:
    """The RGB with the planned footprint tinted red and its centre marked."""
    weight = (record.placement_map.astype(np.float32) / 255.0)[..., None] * 0.55
    out = (record.rgb * (1 - weight) + np.array([255, 30, 30]) * weight).astype(np.uint8)
    u, v = (int(round(float(x))) for x in record.placement_pixel)
    if 0 <= u < out.shape[1] and 0 <= v < out.shape[0]:
        cv2.drawMarker(out, (u, v), (255, 255, 255), cv2.MARKER_CROSS, 12, 2, cv2.LINE_AA)
        cv2.drawMarker(out, (u, v), (200, 0, 0), cv2.MARKER_CROSS, 10, 1, cv2.LINE_AA)
    return out


def _write_image(path: Path, rgb: np.ndarray) -> None:
    ext = path.suffix.lower()
    params = [cv2.IMWRITE_JPEG_QUALITY, 88] if ext == ".jpg" else [cv2.IMWRITE_PNG_COMPRESSION, 6]
    ok, data = cv2.imencode(ext, np.ascontiguousarray(rgb[..., ::-1]), params)
    if not ok:
        raise BilaError(f"cannot encode {path}")
    path.write_bytes(data.tobytes())


def _fmt(value: float | None, digits: int = 3) -> str:
    if value is None or not np.isfinite(value):
        return "n/a"
    return f"{value:.{digits}f}"


def score_label(name: str) -> str:
    """A score's name as a heading shows it ("grounded_obstacle_f1": "grounded obstacle f1")."""
    return name.replace("_", " ")


def _score_names(names: Iterable[str]) -> list[str]:
    names = set(names)
    return [n for n in SCORE_ORDER if n in names] + sorted(names - set(SCORE_ORDER))


def _page(title: str, body: str, depth: int, script: bool = True, extra_head: str = "") -> str:
    up = "../" * depth
    js = f'<script src="{up}site.js" defer></script>' if script else ""
    return (f'<!doctype html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
            '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
            f'<title>{esc(title)}</title>\n<link rel="icon" href="data:,">\n'
            f'<link rel="stylesheet" href="{up}style.css">\n{extra_head}{js}\n</head>\n'
            f"<body>\n{body}\n</body>\n</html>\n")


# ---- the writer ------------------------------------------------------------------------------


@dataclass
class _Card:
    index: int
    room: str
    destination: str
    target: str
    collision: bool
    kinds: list[str]
    splits: list[str]
    caption: str
    search: str
    categories: dict[str, str]
    scores: dict[str, dict[str, float]]
    p_collision: dict[str, float]
    predictions: dict[str, CaptionView]
    references: dict[str, str]
    """The first reference in each language."""


class SiteWriter:
    """Writes the site into ``out``: call `episode` for every episode (in ``order``), then `finish`.

    Layout: ``index.html``, ``episodes/K.html``, ``runs/ID.html`` (one per evaluation),
    ``img/K/*.jpg|png``, ``clips/K.webm`` and ``rerun/K.rrd`` (written by the caller), ``style.css``, ``site.js``.
    """

    def __init__(self, out: str | Path, title: str, order: Sequence[int], evaluations: Sequence[Evaluation] = (),
                 notes: Sequence[str] = ()) -> None:
        self.out = Path(out)
        if not self.out.parent.is_dir():
            raise BilaError(f"cannot write the site into {self.out}: folder {self.out.parent} does not exist; "
                            "create it first")
        if self.out.exists() and not self.out.is_dir():
            raise BilaError(f"cannot write the site into {self.out}: it is a file; give a folder")
        for sub in ("episodes", "img", "clips", "runs"):
            (self.out / sub).mkdir(parents=True, exist_ok=True)
        self.title = title
        self.order = list(order)
        self.position = {k: i for i, k in enumerate(self.order)}
        self.evaluations = list(evaluations)
        self.notes = list(notes)
        ids = [e.id for e in self.evaluations]
        if len(set(ids)) != len(ids):
            raise BilaError(f"two evaluations share an id: {ids}")
        self.cards: list[_Card] = []

    # -- one episode --

    def episode(self, view: EpisodeView) -> None:
        """Write episode ``view``'s page and pictures."""
        r = view.record
        k = int(r.index)
        folder = self.out / "img" / str(k)
        folder.mkdir(exist_ok=True)
        images = [("rgb.jpg", r.rgb, "destination RGB (head camera, before acting)"),
                  ("depth.jpg", colorize_depth(r.depth), "depth (near is bright)"),
                  ("segmentation.png", colorize_segmentation(r.segmentation), "instance segmentation"),
                  ("target.jpg", r.target_rgb, "the target in the hand")]
        overlays = [("placement.jpg", placement_overlay(r), "planned placement (red, + its centre)"),
                    ("attention.jpg", heat_overlay(r.rgb, r.attention),
                     f"policy attention ({r.placement_mode} mode; score {r.placement_score:.2f})")]
        labels = {e.id: e.label for e in self.evaluations}
        for out in view.outputs:
            if out.attention is not None:
                text = f"CAM attention of {labels.get(out.evaluation, out.evaluation)}"
                if out.p_collision is not None:
                    text += f", p(collision) = {out.p_collision:.2f}"
                overlays.append((f"cam-{slug(out.evaluation)}.jpg", heat_overlay(r.rgb, out.attention), text))
        for name, image, _ in images + overlays:
            _write_image(folder / name, image)
        if view.foresight is not None:
            _write_image(folder / RISK_MAP, risk_map(r.rgb, view.foresight))
        else:  # an earlier --foresee site into this folder
            (folder / RISK_MAP).unlink(missing_ok=True)
        page = self._episode_page(view, images, overlays)
        (self.out / "episodes" / f"{k}.html").write_text(page, encoding="utf-8")
        en = [c.text for c in view.captions if c.lang == "en"]
        search = " ".join([c.text for c in view.captions] + [o.caption.text for o in view.outputs if o.caption])
        self.cards.append(_Card(
            k, r.room, r.destination, r.target, bool(r.collision), sorted({o.kind for o in r.outcomes}),
            list(view.splits), en[0] if en else (view.captions[0].text if view.captions else ""), search.lower(),
            {o.evaluation: o.category for o in view.outputs if o.category},
            {o.evaluation: o.scores for o in view.outputs if o.scores},
            {o.evaluation: o.p_collision for o in view.outputs if o.p_collision is not None},
            {o.evaluation: o.caption for o in view.outputs if o.caption},
            {lang: next(c.text for c in view.captions if c.lang == lang) for lang in {c.lang for c in view.captions}}))

    def _episode_page(self, view: EpisodeView, images, overlays) -> str:
        r, k = view.record, int(view.record.index)
        i = self.position.get(k)
        nav = ['<a href="../index.html">all episodes</a>']
        if i is not None and i > 0:
            nav.append(f'<a href="{self.order[i - 1]}.html" rel="prev">&larr; episode {self.order[i - 1]}</a>')
        if i is not None and i + 1 < len(self.order):
            nav.append(f'<a href="{self.order[i + 1]}.html" rel="next">episode {self.order[i + 1]} &rarr;</a>')
        nav += [f'<a href="../runs/{esc(e.id)}.html">ranking: {esc(e.label)}</a>' for e in self.evaluations]
        verdict = "collision" if r.collision else "safe"
        chips = "".join(f'<span class="chip">{esc(s)}</span>' for s in view.splits)
        parts = [f'<nav>{" · ".join(nav)}</nav>',
                 f'<h1>Episode {k}: {esc(r.target)} onto the {esc(r.destination)} in the {esc(r.room)} '
                 f'<span class="verdict {verdict}">{verdict}</span></h1>',
                 f'<p class="meta">{r.n_obstacles} obstacles · {r.steps} steps ({r.steps * TIMESTEP:.2f} s) · '
                 f'released at step {r.release_step} · first hit '
                 f'{"at step " + str(r.first_hit_step) if r.first_hit_step >= 0 else "none"} · splits: {chips}</p>']
        parts.append('<section><h2>Before acting</h2><div class="figures">'
                     + "".join(self._figure(k, n, t) for n, _, t in images) + "</div>"
                     + self._legend(view) + "</section>")
        parts.append('<section><h2>Plan and attention</h2><div class="figures">'
                     + "".join(self._figure(k, n, t) for n, _, t in overlays) + "</div>"
                     + '<p class="note">Attention maps are scaled to their maximum (red: high).</p></section>')
        parts.append(self._clip(view))
        parts.append(self._timeline(view))
        parts.append(self._facts(view))
        parts += [s for s in (futures_section(r.futures, view.names), foresight_section(view.foresight, k)) if s]
        parts.append(self._captions(view))
        if view.outputs:
            parts.append(self._outputs(view))
        return _page(f"episode {k} · {self.title}", "<main>" + "\n".join(parts) + "</main>", 1)

    @staticmethod
    def _figure(k: int, name: str, title: str) -> str:
        return (f'<figure><img src="../img/{k}/{esc(name)}" alt="{esc(title)}" width="224" height="224">'
                f"<figcaption>{esc(title)}</figcaption></figure>")

    @staticmethod
    def _legend(view: EpisodeView) -> str:
        colours = palette(256)
        items = []
        for inst in view.record.instances:
            if inst.pixels <= 0:
                continue
            c = colours[inst.id]
            items.append(f'<li><span class="swatch" style="background:rgb({c[0]},{c[1]},{c[2]})"></span>'
                         f"{esc(view.names.get(inst.id, inst.name))} <small>({esc(inst.role)})</small></li>")
        return f'<ul class="legend" aria-label="segmentation colours">{"".join(items)}</ul>'

    @staticmethod
    def _clip(view: EpisodeView) -> str:
        if view.clip is None:
            return ('<section><h2>Clip</h2><p class="note">No clip: the site was written with --no-clips '
                    "(make one with <code>bila-sim show DIR --episode K --video F.webm</code>).</p></section>")
        agrees = {True: "the replay reproduces the stored events", False: "the replay DIFFERS from the stored events",
                  None: ""}[view.replay_agrees]
        return (f'<section><h2>Clip</h2><video id="clip" src="../clips/{esc(view.clip)}" controls muted loop '
                f'playsinline preload="auto" width="336"></video>'
                f'<p class="note">The placement re-simulated from the stored plan, at half speed; {agrees}.</p>'
                + (f'<p class="note">In 3D, on a timeline: <a id="recording" href="../rerun/{esc(rrd)}" download>'
                   f"the Rerun recording</a> of the same replay (open it with <code>rerun {esc(rrd)}</code>, "
                   f"or <code>rerun --web-viewer {esc(rrd)}</code>).</p>" if (rrd := view.recording) else "")
                + "</section>")

    def _timeline(self, view: EpisodeView) -> str:
        r = view.record
        total = max(int(r.steps), 1)

        def pos(step: int) -> float:
            return 100.0 * min(max(step, 0), total) / total

        release = (f'<span class="release" style="left:{pos(r.release_step):.2f}%" title="grasp released"></span>'
                   if r.release_step >= 0 else "")
        rows = []
        pairs = sorted({(e.a, e.b) for e in r.events})
        for a, b in pairs:
            bars = []
            for e in r.events:
                if (e.a, e.b) == (a, b):
                    width = max(pos(e.offset + 1) - pos(e.onset), 0.25)
                    tip = f"steps {e.onset}-{e.offset}, peak force {e.peak_force:.1f} N"
                    bars.append(f'<span class="bar" style="left:{pos(e.onset):.2f}%;width:{width:.2f}%" '
                                f'title="{esc(tip)}"></span>')
            label = f"{view.names.get(a, str(a))} / {view.names.get(b, str(b))}"
            rows.append(f'<div class="tl-label">{esc(label)}</div>'
                        f'<div class="tl-track">{release}{"".join(bars)}</div>')
        for n, o in enumerate(r.outcomes):
            x = pos(o.step)
            side = "left" if x > 65 else "right"
            cause = f" (after {o.cause + 1})" if o.cause >= 0 else ""
            anchor = f"right:{100 - x:.2f}%" if side == "left" else f"left:{x:.2f}%"
            rows.append(f'<div class="tl-label outcome" data-outcome="{n}">{n + 1}. '
                        f"{esc(outcome_label(r, n, view.names))}{esc(cause)}</div>"
                        f'<div class="tl-track outcome" data-outcome="{n}">{release}'
                        f'<span class="mark" style="left:{x:.2f}%"></span><span class="mark-label {side}" '
                        f'style="{anchor}">step {o.step} ({o.step * TIMESTEP:.2f} s)</span></div>')
        ticks = "".join(f'<span class="tick" style="left:{pos(s):.2f}%">{s * TIMESTEP:.1f} s</span>'
                        for s in range(0, total + 1, max(total // 6 // 50 * 50, 50)))
        if not rows:
            rows.append(f'<div class="tl-label">nothing touched</div><div class="tl-track">{release}</div>')
        return ('<section><h2>Timeline</h2><div class="timeline">' + "".join(rows)
                + f'<div class="tl-label axis">time after the approach starts</div><div class="tl-track axis">{release}'
                  f"{ticks}</div></div>"
                '<p class="note">Bars: contacts between two instances (hover for steps and force); diamonds: '
                "outcomes, one row each; dashed line: the grasp opens.</p></section>")

    def _facts(self, view: EpisodeView) -> str:
        r = view.record
        if not r.outcomes:
            return '<section><h2>Facts</h2><p>No outcomes: nothing was touched.</p></section>'
        items = "".join(f'<li data-outcome="{n}"><span class="k-{esc(o.kind)}">{esc(o.kind)}</span> '
                        f"{esc(outcome_label(r, n, view.names))} <small>step {o.step}</small></li>"
                        for n, o in enumerate(r.outcomes))
        return f'<section><h2>Facts</h2><ol class="facts">{items}</ol></section>'

    def _captions(self, view: EpisodeView) -> str:
        blocks = []
        for lang, title in ((code, get_language(code).name) for code in codes()):
            items = []
            for c in view.captions:
                if c.lang != lang:
                    continue
                stated = " ".join(str(i) for i in c.stated)
                facts = ", ".join(f"{i + 1}" for i in c.stated)
                items.append(f'<li data-stated="{esc(stated)}"><span class="sentence">{highlighted(c)}</span>'
                             f'<span class="states">states {esc(facts) or "nothing"}</span></li>')
            blocks.append(f'<h3>{title}</h3><ol class="captions" lang="{lang}">{"".join(items)}</ol>'
                          if items else f"<h3>{title}</h3><p>none</p>")
        legend = "".join(f'<span class="k-{k}">{k.replace("_", " ")}</span> ' for k in OUTCOME_COLOURS)
        return ('<section><h2>Captions</h2>' + "".join(blocks)
                + f'<p class="note">Highlighted: the phrases that state an outcome ({legend}) and the objects named '
                '(<span class="obj">bold</span>); "states" lists the facts a reference says (hover a caption to '
                "mark them in the timeline and the facts).</p></section>")

    def _outputs(self, view: EpisodeView) -> str:
        labels = {e.id: e for e in self.evaluations}
        refs = "".join(f"<li>{highlighted(c)}</li>" for c in view.captions
                       if c.lang == (labels[view.outputs[0].evaluation].lang if view.outputs[0].evaluation in labels
                                     else "en"))
        truth = "collision" if view.record.collision else "safe"
        blocks = []
        for out in view.outputs:
            ev = labels.get(out.evaluation)
            scores = " · ".join(f"{esc(score_label(name))} <b>{_fmt(out.scores[name])}</b>"
                                for name in _score_names(out.scores))
            facts = [f"p(collision) <b>{_fmt(out.p_collision, 2)}</b> (the record: {truth})"]
            if out.category:
                facts.append(f'error category <span class="category">{esc(out.category)}</span>'
                             f'{": " + esc(out.reason) if out.reason else ""}')
            caption = highlighted(out.caption) if out.caption else "<em>no prediction</em>"
            blocks.append(f'<div class="output"><h3><a href="../runs/{esc(out.evaluation)}.html">'
                          f'{esc(ev.label if ev else out.evaluation)}</a> <small>{esc(ev.method if ev else "")}'
                          f'</small></h3><p class="prediction">{caption}</p>'
                          f'<p class="meta">{" · ".join(facts)}</p>'
                          f'<p class="meta">{scores or "no per-episode scores"}</p></div>')
        return ('<section><h2>Models</h2><div class="outputs">' + "".join(blocks)
                + f'<div class="output refs"><h3>the references</h3><ol>{refs}</ol></div></div>'
                "<p class=\"note\">Each model's caption is highlighted like the references; its scores are the "
                "evaluation's per-episode ones (BLEU, METEOR, ROUGE-L in [0, 1], CIDEr-D in [0, 10], grounded "
                "accuracies 0 or 1).</p></section>")

    # -- the index and the rankings --

    def finish(self) -> SiteSummary:
        if not self.cards:
            raise BilaError("no episodes to write: the selection is empty")
        (self.out / "style.css").write_text(self._fonts() + style_sheet(), encoding="utf-8")
        (self.out / "site.js").write_text(_static("site.js"), encoding="utf-8")
        self.cards.sort(key=lambda c: self.position.get(c.index, c.index))
        (self.out / "index.html").write_text(self._index(), encoding="utf-8")
        for ev in self.evaluations:
            (self.out / "runs" / f"{ev.id}.html").write_text(self._ranking(ev), encoding="utf-8")
        self._remove_stale()
        files = [p for p in self.out.rglob("*") if p.is_file()]
        return SiteSummary(self.out, len(self.cards), len(self.evaluations), len(files),
                           sum(p.stat().st_size for p in files))

    def _remove_stale(self) -> None:
        """Remove the pages and pictures an earlier browse into this folder wrote for episodes and evaluations
        that are not in this one (clips stay: they are reused while current)."""
        keep = {str(c.index) for c in self.cards}
        for page in (self.out / "episodes").glob("*.html"):
            if page.stem.isdigit() and page.stem not in keep:
                page.unlink()
        for folder in (self.out / "img").iterdir():
            if folder.is_dir() and folder.name.isdigit() and folder.name not in keep:
                shutil.rmtree(folder)
        rankings = {f"{ev.id}.html" for ev in self.evaluations}
        for page in (self.out / "runs").glob("*.html"):
            if page.name not in rankings:
                page.unlink()

    def _fonts(self) -> str:
        """Copy IPAexGothic (with its licence) into ``fonts/`` when japanize-matplotlib ships it, so that the
        Japanese captions show on machines without CJK fonts; the style sheet's ``@font-face`` for it."""
        font = japanese_font_file()
        if font is None:
            return ""
        folder = self.out / "fonts"
        folder.mkdir(exist_ok=True)
        for source in (font, *font.parent.glob("IPA_Font_License*.txt")):
            target = folder / source.name
            if not target.exists() or target.stat().st_size != source.stat().st_size:
                shutil.copyfile(source, target)
        return Template(_static("font-face.css")).substitute(file=font.name)

    def _facets(self) -> list[tuple[str, str, list[tuple[str, str]]]]:
        """(filter key, title, [(value, label)]) of every filter of the index."""
        def values(get) -> list[tuple[str, str]]:
            found = sorted({v for c in self.cards for v in get(c)})
            return [(v, v.replace("_", " ")) for v in found]

        facets = [("split", "split", values(lambda c: c.splits)),
                  ("outcome", "outcome", values(lambda c: c.kinds or ["none"])),
                  ("destination", "destination", values(lambda c: [c.destination])),
                  ("room", "room", values(lambda c: [c.room])),
                  ("target", "target", values(lambda c: [c.target])),
                  ("collision", "collision", [("yes", "collision"), ("no", "safe")])]
        for ev in self.evaluations:
            cats = sorted({c.categories[ev.id] for c in self.cards if ev.id in c.categories})
            if cats:
                facets.append((f"category:{ev.id}", f"error category, {ev.label}", [(v, v) for v in cats]))
        return facets

    def _index(self) -> str:
        facets = self._facets()
        selects = []
        for key, title, options in facets:
            opts = "".join(f'<option value="{esc(v)}" data-label="{esc(label)}">{esc(label)}</option>'
                           for v, label in options)
            selects.append(f'<label>{esc(title)}<select data-filter="{esc(key)}">'
                           f'<option value="" data-label="any">any</option>{opts}</select></label>')
        cards = []
        for c in self.cards:
            verdict = "collision" if c.collision else "safe"
            extra = "".join(
                f'<span class="chip">{esc(ev.label)}: {esc(c.categories.get(ev.id, ""))}</span>'
                for ev in self.evaluations if ev.id in c.categories)
            cards.append(f'<a class="card" href="episodes/{c.index}.html" data-episode="{c.index}">'
                         f'<img src="img/{c.index}/rgb.jpg" alt="episode {c.index}" loading="lazy" width="224" '
                         f'height="224"><span class="head">#{c.index} <span class="verdict {verdict}">{verdict}'
                         f"</span></span><span class=\"what\">{esc(c.target)} → {esc(c.destination)}, "
                         f'{esc(c.room)}</span><span class="text">{esc(c.caption)}</span>{extra}</a>')
        data = {"episodes": [{"index": c.index, "text": c.search, "facets": {
            "split": c.splits, "outcome": c.kinds or ["none"], "destination": c.destination, "room": c.room,
            "target": c.target, "collision": "yes" if c.collision else "no",
            **{f"category:{k}": v for k, v in c.categories.items()}}} for c in self.cards]}
        runs = ""
        if self.evaluations:
            rows = []
            for ev in self.evaluations:
                corpus = ", ".join(f"{name} {_fmt(ev.corpus[name], 1)}" for name in _score_names(ev.corpus)
                                   if name in SCORE_ORDER)
                notes = "".join(f"<br><small>{esc(n)}</small>" for n in ev.notes)
                rows.append(f'<li><a href="runs/{esc(ev.id)}.html">{esc(ev.label)}</a>: {esc(ev.method)}, '
                            f"{esc(ev.lang)}; {esc(corpus)}{notes}</li>")
            runs = f'<section><h2>Models</h2><ul class="runs">{"".join(rows)}</ul></section>'
        notes = "".join(f'<p class="note">{esc(n)}</p>' for n in self.notes)
        body = (f"<header><h1>{esc(self.title)}</h1>{notes}</header><main>{runs}"
                f'<form class="filters" role="search" onsubmit="return false">{"".join(selects)}'
                '<label>search the captions<input id="search" type="search" placeholder="words, e.g. tips over">'
                '</label><button type="reset" id="reset">clear</button></form>'
                f'<p id="count" aria-live="polite">{len(self.cards)} of {len(self.cards)} episodes</p>'
                f'<div class="grid" id="grid">{"".join(cards)}</div></main>'
                f'<script type="application/json" id="site-data">{script_json(data)}</script>')
        return _page(self.title, body, 0)

    def _ranking(self, ev: Evaluation) -> str:
        rows = [c for c in self.cards if ev.id in c.predictions or ev.id in c.scores]
        names = _score_names({n for c in rows for n in c.scores.get(ev.id, {})})
        key = RANK_BY if RANK_BY in names else (names[0] if names else None)

        def order(c: _Card) -> tuple:
            value = c.scores.get(ev.id, {}).get(key, np.inf) if key else np.inf
            return (value if np.isfinite(value) else np.inf, c.index)

        rows.sort(key=order)
        head = "".join(f'<th data-sort="num">{esc(score_label(n))}</th>' for n in names)
        body = []
        for rank, c in enumerate(rows, 1):
            scores = c.scores.get(ev.id, {})
            cells = "".join(f'<td class="num" data-value="{_fmt(scores.get(n), 6)}">{_fmt(scores.get(n))}</td>'
                            for n in names)
            prediction = c.predictions.get(ev.id)
            p = c.p_collision.get(ev.id)
            category = c.categories.get(ev.id, "")
            body.append(f'<tr><td class="num" data-value="{rank}">{rank}</td><td class="num" data-value="{c.index}">'
                        f'<a href="../episodes/{c.index}.html">#{c.index}</a></td>'
                        f'<td><a href="../episodes/{c.index}.html"><img src="../img/{c.index}/rgb.jpg" '
                        f'alt="episode {c.index}" width="80" height="80" loading="lazy"></a></td>{cells}'
                        f'<td class="num" data-value="{_fmt(p, 6)}">{_fmt(p, 2)}</td>'
                        f'<td>{"yes" if c.collision else "no"}</td><td>{esc(category)}</td>'
                        f'<td class="text">{highlighted(prediction) if prediction else ""}</td>'
                        f'<td class="text">{esc(c.references.get(ev.lang, ""))}</td></tr>')
        counts = Counter(c.categories[ev.id] for c in rows if ev.id in c.categories)
        summary = ", ".join(f"{esc(k)}: {v}" for k, v in counts.most_common())
        notes = "".join(f'<p class="note">{esc(n)}</p>' for n in ev.notes)
        table = ('<table class="ranking sortable"><thead><tr><th data-sort="num">rank</th>'
                 f'<th data-sort="num">episode</th><th></th>{head}<th data-sort="num">p(collision)</th>'
                 "<th>collision</th><th>error category</th><th>prediction</th><th>first reference</th></tr></thead>"
                 f'<tbody>{"".join(body)}</tbody></table>')
        table = f'<div class="scroll">{table}</div>'
        text = (f'<nav><a href="../index.html">all episodes</a></nav><main class="wide"><h1>{esc(ev.label)}: '
                f'episodes by {esc(key or "episode")}, worst first</h1><p class="meta">run {esc(ev.run)} · evaluation '
                f"{esc(ev.name)} · {esc(ev.method)} · {esc(ev.lang)} · {len(rows)} episodes"
                f'{" · " + summary if summary else ""}</p>{notes}'
                '<p class="note">Click a column heading to sort by it.</p>' + table + "</main>")
        return _page(f"{ev.label} · {self.title}", text, 1)
