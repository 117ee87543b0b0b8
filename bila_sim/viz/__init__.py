"""Pictures for people: colours, labelled images, the preview contact sheet and the episode sheet.

Nothing here chooses a matplotlib backend or changes global state: figures are
drawn on `matplotlib.figure.Figure` objects and saved directly. matplotlib is
imported only when a figure is drawn (`episode_sheet`, `japanese_font`), so
``import bila_sim`` stays light.
"""

from bila_sim.viz.colours import colorize_depth, colorize_segmentation, palette
from bila_sim.viz.preview import contact_sheet, label, observation_strip, write_png

__all__ = ["colorize_depth", "colorize_segmentation", "contact_sheet", "episode_sheet", "japanese_font", "label",
           "observation_strip", "palette", "write_png"]


def __getattr__(name: str):
    if name == "episode_sheet":
        from bila_sim.viz.sheet import episode_sheet

        return episode_sheet
    if name == "japanese_font":
        from bila_sim.viz.fonts import japanese_font

        return japanese_font
    raise AttributeError(f"module 'bila_sim.viz' has no attribute {name!r}")
