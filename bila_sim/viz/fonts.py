"""Fonts for pictures that show Japanese text."""

from __future__ import annotations

import importlib.util
from pathlib import Path

from matplotlib import font_manager


def japanese_font() -> font_manager.FontProperties | None:
    """IPAexGothic, shipped inside the japanize-matplotlib wheel (no system fonts needed)."""
    spec = importlib.util.find_spec("japanize_matplotlib")
    if spec is None or spec.origin is None:
        return None
    path = Path(spec.origin).parent / "fonts" / "ipaexg.ttf"
    return font_manager.FontProperties(fname=str(path)) if path.exists() else None
