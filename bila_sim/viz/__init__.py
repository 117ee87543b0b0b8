"""Pictures for people: colours, labelled images, the preview contact sheet, the Japanese font, video writing.

Nothing here chooses a matplotlib backend or changes global state, and nothing
here reads a dataset (the pictures of stored episodes are `bila_sim.report`'s).
matplotlib is imported only when it is used (`japanese_font`), and PyAV only when
a video is written, so ``import bila_sim`` stays light.
"""

from bila_sim.viz.colours import OUTCOME_COLOURS, colorize_depth, colorize_segmentation, palette
from bila_sim.viz.fonts import japanese_font, japanese_font_file
from bila_sim.viz.preview import contact_sheet, label, observation_strip, write_png
from bila_sim.viz.video import ClipInfo, write_video

__all__ = ["OUTCOME_COLOURS", "ClipInfo", "colorize_depth", "colorize_segmentation", "contact_sheet",
           "japanese_font", "japanese_font_file", "label", "observation_strip", "palette", "write_png",
           "write_video"]
