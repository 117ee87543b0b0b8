"""The outputs made for people from a dataset and its runs: the data card, the browse site, the
episode sheet and the clips.

This layer sits between the command line and the data: it reads datasets and
run folders through `bila_sim.data` and draws with `bila_sim.viz` (colours,
fonts, labelled images, video writing), which knows nothing of datasets.
matplotlib is imported only when a sheet is drawn (`episode_sheet`).
"""

from bila_sim.report.browse import BrowseSummary, browse, caption_spans, read_run
from bila_sim.report.card import write_card
from bila_sim.report.clips import episode_clip, render_clips
from bila_sim.report.site import SiteWriter
from bila_sim.report.views import CaptionView, EpisodeView, Evaluation, ModelOutput, SiteSummary

__all__ = ["BrowseSummary", "CaptionView", "EpisodeView", "Evaluation", "ModelOutput", "SiteSummary", "SiteWriter",
           "browse", "caption_spans", "episode_clip", "episode_sheet", "read_run", "render_clips", "write_card"]


def __getattr__(name: str):
    if name == "episode_sheet":
        from bila_sim.report.sheet import episode_sheet

        return episode_sheet
    raise AttributeError(f"module 'bila_sim.report' has no attribute {name!r}")
