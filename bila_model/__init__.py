"""bila_model: collision captioning models trained on bila_sim episodes.

The models (the CAM, NNFCM and the SAT / RFCM baselines) live in `bila_model.models`, their
training in `bila_model.train`, the experiments behind ``bila-model`` in `bila_model.experiments`.
It is one distribution with bila_sim, so its version is bila_sim's.
"""

from bila_sim import __version__

__all__ = ["__version__"]
