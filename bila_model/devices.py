"""Where the models run: ``--device auto|cpu|cuda|cuda:N``, mixed precision, moving batches.

* ``auto`` (the default of the command line) is CUDA when this torch is a CUDA
  build and a GPU is visible, else the CPU. ``cuda`` is GPU 0, or under torchrun the
  GPU of the process's ``LOCAL_RANK`` (one process per GPU). ``cuda:N`` is GPU N;
  under torchrun with several processes on a node it is refused (they would all
  share GPU N). What cannot be satisfied fails in one line that says what to do
  (`bila_sim.ConfigError`), before any work.
* Precision: on CUDA the model being trained runs under bf16 autocast (`autocast`;
  parameters, gradients and Adam's state stay fp32, and bf16 needs no loss
  scaling); on GPUs without native bf16 (before Ampere) and on the CPU it runs in
  fp32 (CPU autocast is slower than fp32 for these small convolutions). Everything
  that is not training runs in fp32 on every device: the frozen CAM's features, the
  datastore's keys, decoding and the test metrics. The kNN keys and the queries must
  be computed alike, and bf16's 8-bit mantissa would blur both their distances and
  beam-search ties; the models are small, so fp32 inference is not what is slow. (fp32 as
  torch defines it on a GPU: cuDNN may run convolutions in TF32 on Ampere and later.)
* Batches are built on the CPU from the in-memory arrays (uint8 images, float16 CAM
  features) and moved with `to_device`; images are scaled to floats after the move,
  so a GPU receives a quarter of the bytes.
"""

from __future__ import annotations

import contextlib
import os
import platform
import re
from collections.abc import Mapping

import numpy as np
import torch

from bila_sim import ConfigError, __version__

CHOICES = "auto, cpu, cuda or cuda:N"
"""What ``--device`` accepts (for help texts and errors)."""


def _env_int(name: str) -> int | None:
    value = os.environ.get(name)
    return int(value) if value not in (None, "") else None


def resolve(spec: str | torch.device | None = "auto") -> torch.device:
    """The `torch.device` that ``spec`` (``auto``, ``cpu``, ``cuda``, ``cuda:N`` or a device) names here.

    Raises `bila_sim.ConfigError` (one line, what to do) for a spec of another form,
    CUDA without a CUDA build or a visible GPU, or a GPU index that does not exist.
    """
    text = str(spec if spec is not None else "auto").strip().lower()
    local_rank = _env_int("LOCAL_RANK")  # set by torchrun, one process per GPU
    if text == "cpu":
        return torch.device("cpu")
    if text == "auto":
        if not torch.cuda.is_available():
            return torch.device("cpu")
        text = "cuda"
    match = re.fullmatch(r"cuda(?::(\d+))?", text)
    if match is None:
        raise ConfigError(f"--device {spec}: expected {CHOICES} (N a GPU index)")
    if not torch.cuda.is_available():
        why = ("this torch is a CPU-only build" if torch.version.cuda is None
               else "no GPU is visible (check nvidia-smi and CUDA_VISIBLE_DEVICES)")
        raise ConfigError(f"--device {spec}: {why}; use --device cpu, or auto to fall back to the CPU")
    count = torch.cuda.device_count()
    if match.group(1) is not None:
        index = int(match.group(1))
        if (_env_int("LOCAL_WORLD_SIZE") or 1) > 1:
            raise ConfigError(f"--device {spec} under torchrun with several processes per node: use --device cuda, "
                              "each process then takes the GPU of its LOCAL_RANK")
        if index >= count:
            raise ConfigError(f"--device {spec}: only {count} GPU(s) visible (cuda:0 to cuda:{count - 1}); "
                              "pick one of those, or --device cuda")
        return torch.device("cuda", index)
    index = local_rank or 0
    if index >= count:
        raise ConfigError(f"--device {spec}: process LOCAL_RANK={index} has no GPU of its own ({count} visible); "
                          f"run torchrun --nproc_per_node {count} or fewer, or use --device cpu")
    return torch.device("cuda", index)


def precision(device: torch.device) -> str:
    """``"bf16"`` where training runs under bf16 autocast (a CUDA GPU with native bf16), else ``"fp32"``."""
    if device.type != "cuda":
        return "fp32"
    try:
        native = torch.cuda.is_bf16_supported(including_emulation=False)
    except TypeError:  # a torch without the keyword
        native = torch.cuda.is_bf16_supported()
    return "bf16" if native else "fp32"


def autocast(device: torch.device) -> contextlib.AbstractContextManager:
    """The mixed precision of training on ``device``: bf16 autocast on CUDA (see `precision`), else nothing."""
    if precision(device) == "bf16":
        return torch.autocast("cuda", dtype=torch.bfloat16)
    return contextlib.nullcontext()


def to_device(batch: Mapping[str, object], device: torch.device | None) -> dict:
    """``batch`` with its tensors on ``device`` (the same objects when they are there already)."""
    if device is None:
        return dict(batch)
    non_blocking = device.type == "cuda"
    return {k: v.to(device, non_blocking=non_blocking) if isinstance(v, torch.Tensor) else v
            for k, v in batch.items()}


def module_device(module: torch.nn.Module) -> torch.device:
    """The device of ``module``'s parameters (the CPU for a module without any)."""
    for parameter in module.parameters():
        return parameter.device
    return torch.device("cpu")


def describe(device: torch.device) -> str:
    """``cpu`` or ``cuda:0 (NVIDIA H100 80GB HBM3)``."""
    if device.type == "cuda":
        return f"{device} ({torch.cuda.get_device_name(device)})"
    return str(device)


def versions() -> dict[str, str | None]:
    """The versions a run's numbers depend on: bila, torch (and its CUDA), numpy, Python."""
    return {"bila": __version__, "torch": torch.__version__, "cuda": torch.version.cuda, "numpy": np.__version__,
            "python": platform.python_version()}
