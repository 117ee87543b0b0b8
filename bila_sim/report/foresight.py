"""The episode page's futures and counterfactual placements (`bila_sim.report.site` calls these).

Two sections, each only when there is something to show: *Futures*, the episode's stored rollouts
under the execution noise (`bila-sim futures`): p(collision), whether every rollout has the stored
outcome's facts, and the most likely facts; and *Counterfactual placements* (``bila-sim browse
--foresee M``): the candidates of `bila_sim.data.foresee.foresee` as a risk map over the head
camera's image, each footprint filled by its p(collision) from green (0) to red (1), the stored
plan's footprint outlined in white and its centre marked with a white cross, the safest candidate's
with a green star, and the same numbers as a sortable table.
"""

from __future__ import annotations

import math
from html import escape as esc

import cv2
import numpy as np

from bila_sim.data.foresee import Foresight
from bila_sim.episode.foresee import STORED, Risk
from bila_sim.episode.futures import Futures, fact_keys
from bila_sim.facts import OUTCOME_VERBS
from bila_sim.world.layout import corners

RISK_MAP = "risk-map.png"
"""The risk map's file name in the episode's image folder."""
SCALE = 2
"""The risk map is drawn at twice the image size, so that its numbers and marks can be read."""
TOP_FACTS = 8
"""The most likely facts the futures section lists (p(collision) aside)."""

_SAFE, _MID, _RISKY = np.array([46, 160, 67]), np.array([240, 200, 40]), np.array([210, 30, 30])


def risk_colour(p: float) -> tuple[int, int, int]:
    """Green at 0, yellow at 0.5, red at 1 (grey when unknown)."""
    if math.isnan(p):
        return (150, 150, 150)
    p = min(max(p, 0.0), 1.0)
    c = _SAFE + (_MID - _SAFE) * (2 * p) if p < 0.5 else _MID + (_RISKY - _MID) * (2 * p - 1)
    return tuple(int(round(float(v))) for v in c)


def footprint(foresight: Foresight, risk: Risk) -> np.ndarray:
    """The corners (4, 2) of ``risk``'s target footprint on its board, in risk-map pixels."""
    x, y, z = (float(v) for v in risk.plan.position)
    foot = corners(x, y, risk.plan.yaw, foresight.half)
    uv, _ = foresight.camera.project(np.column_stack([foot, np.full(4, z)]))
    return np.round(uv * SCALE * 16).astype(np.int32)  # 4 bits of sub-pixel precision (cv2 ``shift``)


def risk_map(rgb: np.ndarray, foresight: Foresight) -> np.ndarray:
    """``rgb`` (the head camera's image) at `SCALE` times its size with every candidate's footprint filled by
    its risk colour and numbered, the stored plan's outlined in white, the stored plan and the safest marked."""
    h, w = rgb.shape[:2]
    out = cv2.resize(rgb, (w * SCALE, h * SCALE), interpolation=cv2.INTER_LINEAR)
    best = foresight.safest
    every = (*sorted(foresight.candidates, key=lambda r: r.key, reverse=True), foresight.stored)
    fill = out.copy()
    for risk in every:  # the safest candidate last, on top, then the stored plan
        cv2.fillPoly(fill, [footprint(foresight, risk)], risk_colour(risk.p_collision), cv2.LINE_AA, 4)
    out = cv2.addWeighted(out, 0.45, fill, 0.55, 0.0)
    for risk in every:
        edge = (255, 255, 255) if risk is foresight.stored else (30, 30, 30)
        cv2.polylines(out, [footprint(foresight, risk)], True, edge, 2 if risk is foresight.stored else 1,
                      cv2.LINE_AA, 4)
    for risk in foresight.candidates:
        u, v = _pixel(risk)
        for colour, thickness in (((0, 0, 0), 3), ((255, 255, 255), 1)):
            cv2.putText(out, str(risk.candidate), (u + 5, v - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, colour, thickness,
                        cv2.LINE_AA)
    if best is not None:
        u, v = _pixel(best)
        cv2.drawMarker(out, (u, v), (0, 0, 0), cv2.MARKER_STAR, 18, 4, cv2.LINE_AA)
        cv2.drawMarker(out, (u, v), (60, 230, 90), cv2.MARKER_STAR, 16, 2, cv2.LINE_AA)
    u, v = _pixel(foresight.stored)
    cv2.drawMarker(out, (u, v), (0, 0, 0), cv2.MARKER_CROSS, 18, 4, cv2.LINE_AA)
    cv2.drawMarker(out, (u, v), (255, 255, 255), cv2.MARKER_CROSS, 16, 2, cv2.LINE_AA)
    return out


def _pixel(risk: Risk) -> tuple[int, int]:
    u, v = (float(x) for x in risk.plan.pixel)
    return int(round(u * SCALE)), int(round(v * SCALE))


def _num(value: float) -> str:
    return "n/a" if math.isnan(value) else f"{value:.2f}"


def fact_label(key: tuple[str, int, int], names: dict[int, str]) -> str:
    """A fact of `bila_sim.episode.futures.PROBABILITY_KINDS` as a person reads it ("vase tips over")."""
    kind, subject, obj = key
    who = names.get(subject, str(subject))
    if kind == "collision":
        return "a collision"
    if kind == "touched":
        return f"{who} is touched"
    if kind == "primary":
        return f"{who} is the obstacle struck first"
    text = f"{who} {OUTCOME_VERBS.get(kind, kind)}"
    return text + (f" {names.get(obj, str(obj))}" if obj >= 0 else "")


def futures_section(futures: Futures | None, names: dict[int, str]) -> str:
    """The *Futures* section (empty without noisy rollouts)."""
    if futures is None or not futures.noisy:
        return ""
    n = len(futures.noisy)
    nominal = fact_keys(futures.nominal)
    likely = sorted(((p, key) for key, p in futures.probabilities.items() if key[0] != "collision" and p > 0),
                    key=lambda item: (-item[0], item[1]))[:TOP_FACTS]
    unlikely = sorted((0.0, key) for key in nominal - set(futures.probabilities) if key[0] != "collision")
    items = "".join(f"<li><b>{p:.2f}</b> {esc(fact_label(key, names))}"
                    f'{" <small>(in the stored outcome)</small>" if key in nominal else ""}</li>'
                    for p, key in likely + unlikely)
    stable = ("yes: every noisy rollout has the stored outcome's facts" if futures.stable
              else "no: some noisy rollouts differ from the stored outcome")
    rejected = len(futures.rollouts) - 1 - n
    return (f'<section id="futures"><h2>Futures</h2><p class="meta">{n} noisy rollouts of the stored plan'
            f'{f" ({rejected} rejected)" if rejected else ""} · p(collision) <b>{futures.p("collision"):.2f}</b> · '
            f"stable: {stable}</p>"
            + (f'<ol class="facts">{items}</ol>' if items else "<p>No obstacle is touched in any rollout.</p>")
            + '<p class="note">What the stored plan leads to under the execution noise (<code>bila-sim futures'
              "</code>): each fact's share of the noisy rollouts, the most likely first, then the stored outcome's "
              "facts that no noisy rollout has.</p></section>")


def foresight_section(foresight: Foresight | None, k: int) -> str:
    """The *Counterfactual placements* section (empty without a `Foresight`)."""
    if foresight is None:
        return ""
    best = foresight.safest
    rows = []
    for risk in (foresight.stored, *sorted(foresight.candidates, key=lambda r: r.key)):
        stored = risk.candidate == STORED
        name = "stored plan" if stored else f"{risk.candidate}{' (safest)' if risk is best else ''}"
        score = foresight.stored.plan.score if stored else float(foresight.scores[risk.candidate - 1])
        cells = "".join(f'<td class="num" data-value="{"" if math.isnan(v) else f"{v:.6f}"}">{_num(v)}</td>'
                        for v in (score, risk.p_collision, risk.p_major, risk.touched))
        rows.append(f'<tr class="{"stored" if stored else "candidate"}"><td data-value="{risk.candidate}">'
                    f"{esc(name)}</td>{cells}<td class=\"num\">{len(risk.facts)}</td></tr>")
    summary = (f"safest: candidate {best.candidate}, p(collision) {best.p_collision:.2f}, against "
               f"{_num(foresight.stored.p_collision)} for the stored plan" if best else "no candidate has an "
               "accepted rollout")
    noise = foresight.noise
    return (f'<section id="foresight"><h2>Counterfactual placements</h2><div class="figures">'
            f'<figure class="wide"><img src="../img/{k}/{RISK_MAP}" alt="risk map of the candidate placements" '
            f'width="448" height="448"><figcaption>{len(foresight.candidates)} candidates, each footprint filled by '
            "its p(collision) (green 0, red 1); white outline and cross: the stored plan; green star: the safest"
            "</figcaption>"
            f'</figure><div class="scroll"><table class="sortable candidates"><thead><tr>'
            '<th data-sort="num">candidate</th><th data-sort="num">attention</th><th data-sort="num">p(collision)'
            '</th><th data-sort="num">p(major)</th><th data-sort="num">touched</th><th>rollouts</th></tr></thead>'
            f'<tbody>{"".join(rows)}</tbody></table></div></div><p class="meta">{esc(summary)}</p>'
            f'<p class="note">Each candidate executed {foresight.rollouts} times under the execution noise '
            f"(position sd {noise.position_sd * 1000:g} mm, yaw sd {noise.yaw_sd:g} degrees, release sd "
            f"{noise.release_sd * 1000:g} mm; <code>bila-sim foresee DIR --episode {k}</code>): p(major) is "
            "that an obstacle tips over, falls off or rolls, touched the expected number of obstacles touched, "
            "attention the policy's score (mean attention over the footprint).</p></section>")
