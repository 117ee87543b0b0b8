"""The one Japanese font: IPAexGothic, shipped inside the japanize-matplotlib wheel (no system fonts needed).

Pictures (matplotlib, PIL) and the browse site (a copied font file) all find it here;
matplotlib is imported only by `japanese_font`, so the preview stays light.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from matplotlib.font_manager import FontProperties


def japanese_font_file() -> Path | None:
    """IPAexGothic's file inside the japanize-matplotlib package, or None when it is not installed."""
    spec = importlib.util.find_spec("japanize_matplotlib")
    if spec is None or spec.origin is None:
        return None
    path = Path(spec.origin).parent / "fonts" / "ipaexg.ttf"
    return path if path.exists() else None


def japanese_font() -> FontProperties | None:
    """IPAexGothic as matplotlib font properties, or None when japanize-matplotlib is not installed."""
    from matplotlib import font_manager

    path = japanese_font_file()
    return font_manager.FontProperties(fname=str(path)) if path is not None else None
