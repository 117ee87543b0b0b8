"""What the exports (`bila_sim.data.export`: ``hf``; `bila_sim.data.export_lerobot`: ``lerobot``) share: the
report of what was written, the check of the folder to write, and an episode's outcomes, captions and futures
as plain rows (lists of dicts, the form both parquet writers take).

It is its own module so that the dispatcher in ``export`` can import the LeRobot writer while that writer
uses these without importing ``export`` back (no import cycle between the two).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from bila_sim.episode.futures import Futures
from bila_sim.errors import ConfigError
from bila_sim.facts import Outcome
from bila_sim.language.grammar import Caption


@dataclass
class ExportReport:
    """What an export wrote: rows per configuration (bila split) and split (part), and any more to say."""

    out: Path
    format: str
    rows: dict[str, dict[str, int]] = field(default_factory=dict)
    details: list[str] = field(default_factory=list)
    """Further lines of the summary (the LeRobot export: frames, fps, videos)."""

    def lines(self) -> list[str]:
        n = len(self.rows)
        out = [f"wrote {self.out} ({self.format}): {n} configuration{'' if n == 1 else 's'}"]
        for config, splits in self.rows.items():
            out.append(f"  {config}: " + ", ".join(f"{split} {count}" for split, count in splits.items()))
        return out + [f"  {line}" for line in self.details]


def check_out(out: Path) -> None:
    """Refuse an ``--out`` that exists or whose parent folder does not: an export never overwrites."""
    if out.exists():
        raise ConfigError(f"{out} already exists; give a new folder to --out (or delete this one)")
    if not out.parent.is_dir():
        raise ConfigError(f"cannot write {out}: folder {out.parent} does not exist; create it first")


def outcome_rows(outcomes: Iterable[Outcome]) -> list[dict[str, object]]:
    """Outcomes with every field of `bila_sim.Outcome`."""
    return [{"kind": o.kind, "subject": o.subject, "object": o.object, "step": o.step, "cause": o.cause,
             "evidence": o.evidence, "impulse": o.impulse, "speed": o.speed} for o in outcomes]


def caption_rows(captions: Iterable[Caption]) -> list[dict[str, object]]:
    """Captions with their language, text, stated outcomes and canonical facts."""
    return [{"lang": c.lang, "text": c.text, "stated": list(c.stated), "facts": list(c.facts)} for c in captions]


def probability_rows(futures: Futures | None) -> list[dict[str, object]]:
    """The futures' probability of every fact (kind, subject, object, p); none without futures."""
    return [{"kind": k, "subject": s, "object": o, "p": p}
            for (k, s, o), p in (futures.probabilities.items() if futures else ())]
