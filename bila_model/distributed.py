"""Training on several processes (torchrun), with results that do not depend on how many.

``torchrun --nproc_per_node N -m bila_model.cli train ...`` (or multi-node torchrun)
starts N processes with ``RANK``, ``WORLD_SIZE`` and ``LOCAL_RANK`` in their
environment; `session` reads them, joins the process group (gloo on the CPU, NCCL on
CUDA with the GPU ``cuda:LOCAL_RANK``) and leaves it at the end. A world of one
process (a plain ``bila-model train``) creates no process group at all, and every
helper here is then a plain local call.

What keeps the result independent of the number of processes, beyond float noise:

* Every rank draws the same global batch order and the same per-sample randomness
  (which reference caption) from the same seeded generator, builds the same global
  batch, and takes its contiguous `Shard` of it (sizes differ by at most one row; a
  rank may get none when a last batch has fewer rows than there are ranks).
* Each rank's loss terms are scaled (`Shard.share`) so that their mean over ranks is
  the global batch's value; DDP averages gradients over ranks, so the step is the
  one a single process takes on the whole batch, even when a batch does not split
  evenly. Token means count the tokens of the whole batch; the InfoNCE's negatives
  are the whole batch (`Shard.gather`, with gradients).
* BatchNorm (the CAM's) uses the statistics of the whole batch (`GlobalBatchNorm`:
  torch's SyncBatchNorm runs on GPUs only, this one on gloo and NCCL alike).
* Validation and test batches are whole batches spread over the ranks and gathered
  back in order (`map_batches`), so every rank gets the same numbers as one process.
* Dropout masks are drawn per rank and cannot match one process's: with dropout the
  runs are statistically alike, not equal (the equality test uses dropout 0).

Rank 0 alone writes the run folder (checkpoints, logs, curves); anything it reads or
decides that the others need is broadcast (`on_main`), so a multi-node run needs the
data on every node but the run folder only on rank 0's (and the frozen CAM run, for a
captioner, on every node).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any, TypeVar

import torch
import torch.distributed as dist
from torch import Tensor, nn

from bila_model.devices import resolve
from bila_sim import BilaError, ConfigError

T = TypeVar("T")


def environment() -> tuple[int, int, int]:
    """(rank, world size, local rank) from torchrun's environment; (0, 1, 0) outside it."""
    try:
        rank, world, local = (int(os.environ.get(k) or d) for k, d in (("RANK", 0), ("WORLD_SIZE", 1),
                                                                        ("LOCAL_RANK", 0)))
    except ValueError:
        raise ConfigError("RANK, WORLD_SIZE and LOCAL_RANK must be integers (torchrun sets them)") from None
    if world < 1 or not 0 <= rank < world:
        raise ConfigError(f"RANK={rank} and WORLD_SIZE={world} do not fit together; start the run with torchrun")
    return rank, world, local


@dataclass(frozen=True)
class Context:
    """This process's place in the run: rank, world size, its device and the backend (None alone)."""

    rank: int = 0
    world: int = 1
    local_rank: int = 0
    device: torch.device = torch.device("cpu")
    backend: str | None = None

    @property
    def is_main(self) -> bool:
        """Rank 0: the process that writes the run folder and prints."""
        return self.rank == 0


def backend_for(device: torch.device) -> str:
    return "nccl" if device.type == "cuda" else "gloo"


def current(device: str | torch.device | None = "auto") -> Context:
    """The context of this process, for ``device``, whether or not a process group exists yet."""
    rank, world, local = environment()
    resolved = resolve(device)
    if dist.is_available() and dist.is_initialized():
        rank, world = dist.get_rank(), dist.get_world_size()
        return Context(rank, world, local, resolved, dist.get_backend() if world > 1 else None)
    return Context(rank, world, local, resolved, backend_for(resolved) if world > 1 else None)


@contextlib.contextmanager
def session(device: str | torch.device | None = "auto") -> Iterator[Context]:
    """The process group of a torchrun world, joined for the ``with`` block (and left after it).

    Nested sessions, or a process group the caller made, are reused and left alone.
    A world of one process creates none.
    """
    context = current(device)
    created = False
    if context.world > 1 and not dist.is_available():
        raise ConfigError("this torch has no torch.distributed; run one process, without torchrun")
    if context.world > 1 and not dist.is_initialized():
        if context.device.type == "cuda":
            torch.cuda.set_device(context.device)
            dist.init_process_group("nccl", device_id=context.device)
        else:
            dist.init_process_group("gloo")
        created = True
    elif context.world > 1 and context.device.type == "cuda":
        torch.cuda.set_device(context.device)
    try:
        yield current(context.device)
    finally:
        if created:
            dist.destroy_process_group()


def _active(context: Context | None) -> bool:
    return context is not None and context.world > 1


# ---- collectives on objects: decisions, files read by rank 0, gathered results -----------------
def broadcast_object(context: Context | None, value: T) -> T:
    """Rank 0's ``value`` on every rank."""
    if not _active(context):
        return value
    box = [value if context.is_main else None]
    dist.broadcast_object_list(box, src=0)
    return box[0]


def on_main(context: Context | None, fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
    """``fn(*args, **kwargs)`` on rank 0 only (it writes, or reads what only it may see); its
    result on every rank, and its exception raised on every rank (no rank is left waiting)."""
    if not _active(context):
        return fn(*args, **kwargs)
    outcome: tuple = ("ok", None)
    error: BaseException | None = None
    if context.is_main:
        try:
            outcome = ("ok", fn(*args, **kwargs))
        except Exception as exc:  # every failure is passed on, then raised as it was on rank 0
            error = exc
            outcome = ("error", type(exc) if isinstance(exc, BilaError) else RuntimeError,
                       str(exc) if isinstance(exc, BilaError) else f"rank 0 failed: {type(exc).__name__}: {exc}")
    outcome = broadcast_object(context, outcome)
    if error is not None:
        raise error
    if outcome[0] == "error":
        exc = outcome[1](outcome[2])
        exc.bila_from_main = True  # the command line prints it on rank 0 only
        raise exc
    return outcome[1]


def barrier(context: Context | None) -> None:
    if _active(context):
        dist.barrier()


@contextlib.contextmanager
def main_first(context: Context | None) -> Iterator[None]:
    """Rank 0 runs the block first, then the others (e.g. rank 0 decodes a dataset and writes its
    cache, which the others then read instead of writing the same file at once)."""
    if _active(context) and not context.is_main:
        dist.barrier()
    yield
    if _active(context) and context.is_main:
        dist.barrier()


def all_gather_objects(context: Context | None, value: T) -> list[T]:
    """Every rank's ``value``, in rank order."""
    if not _active(context):
        return [value]
    out: list = [None] * context.world
    dist.all_gather_object(out, value)
    return out


def map_batches(context: Context | None, fn: Callable[[int], T], n: int) -> list[T]:
    """``[fn(0), ..., fn(n - 1)]`` on every rank, batch ``i`` computed by rank ``i % world``.

    For evaluation: whole batches, as one process forms them, so the gathered results
    are those of one process; ``fn`` must not call collectives (ranks run different counts).
    """
    if not _active(context):
        return [fn(i) for i in range(n)]
    mine = {i: fn(i) for i in range(context.rank, n, context.world)}
    merged: dict[int, T] = {}
    for part in all_gather_objects(context, mine):
        merged.update(part)
    return [merged[i] for i in range(n)]


def mean_over_ranks(context: Context | None, values: Tensor) -> Tensor:
    """The mean over ranks of ``values`` (no gradient), e.g. logged loss terms."""
    if not _active(context):
        return values
    total = values.detach().clone()
    dist.all_reduce(total)
    return total / context.world


# ---- a rank's part of a global batch -------------------------------------------------------------
class _GatherRows(torch.autograd.Function):
    """All ranks' rows (of different counts) in rank order; the gradient of a rank's rows is the
    sum over ranks of the gradients their losses send back (the whole batch's, as in one process)."""

    @staticmethod
    def forward(ctx, x: Tensor, sizes: tuple[int, ...], rank: int) -> Tensor:
        ctx.sizes, ctx.rank = sizes, rank
        padded = x.new_zeros((max(sizes), *x.shape[1:]))
        padded[: x.shape[0]] = x
        parts = [torch.empty_like(padded) for _ in sizes]
        dist.all_gather(parts, padded)
        return torch.cat([part[:size] for part, size in zip(parts, sizes, strict=True)])

    @staticmethod
    def backward(ctx, grad: Tensor) -> tuple[Tensor, None, None]:
        grad = grad.contiguous().clone()
        dist.all_reduce(grad)
        start = sum(ctx.sizes[: ctx.rank])
        return grad[start:start + ctx.sizes[ctx.rank]], None, None


def gather_rows(x: Tensor, sizes: tuple[int, ...], rank: int) -> Tensor:
    """``x`` (this rank's ``sizes[rank]`` rows) beside every other rank's, with gradients."""
    return _GatherRows.apply(x, tuple(sizes), rank)


def split_sizes(n: int, world: int) -> tuple[int, ...]:
    """Rows per rank of a batch of ``n``: contiguous, the first ``n % world`` ranks one more."""
    return tuple(n // world + (r < n % world) for r in range(world))


@dataclass(frozen=True)
class Shard:
    """This rank's rows ``[start, stop)`` of a global batch of ``total`` rows split as ``sizes``.

    Loss code given a shard returns, for each term, this rank's part scaled so that the
    mean over ranks is the value of the whole batch: `share` for a mean over samples or
    tokens, `gather` for terms over pairs of samples (the InfoNCE's negatives).
    """

    rank: int
    sizes: tuple[int, ...]

    @classmethod
    def of(cls, context: Context, n: int) -> Shard:
        return cls(context.rank, split_sizes(n, context.world))

    @property
    def world(self) -> int:
        return len(self.sizes)

    @property
    def start(self) -> int:
        return sum(self.sizes[: self.rank])

    @property
    def stop(self) -> int:
        return self.start + self.sizes[self.rank]

    @property
    def total(self) -> int:
        return sum(self.sizes)

    def rows(self, batch: dict[str, Tensor]) -> dict[str, Tensor]:
        """This rank's rows of every tensor of a global batch."""
        return {k: v[self.start:self.stop] for k, v in batch.items()}

    def share(self, local_sum: Tensor, count: int | Tensor) -> Tensor:
        """This rank's term of the mean ``sum / count`` over the whole batch: ``world * local_sum / count``.

        ``count`` is the whole batch's count (an int), or this rank's as a tensor (it is then
        summed over ranks, e.g. the tokens of a token mean).
        """
        if isinstance(count, Tensor):
            count = count.detach().to(local_sum.device, torch.float32).clone()
            dist.all_reduce(count)
            return local_sum * (self.world / count.clamp(min=1.0))
        return local_sum * (self.world / max(count, 1))

    def gather(self, x: Tensor) -> Tensor:
        """The whole batch's rows of ``x`` (this rank's ``x`` is its own rows), with gradients."""
        return gather_rows(x, self.sizes, self.rank)


# ---- BatchNorm over the whole batch --------------------------------------------------------------
class GlobalBatchNorm(nn.BatchNorm2d):
    """`nn.BatchNorm2d` whose training statistics are the whole batch's, over every rank.

    Each rank gathers every rank's (count, mean, sum of squared deviations) per channel
    (with gradients) and combines them exactly (Chan's parallel variance), so the
    normalisation, its gradient and the running statistics are those of one process on
    the whole batch; a rank with no rows contributes nothing. Outside training, or
    alone, it is `nn.BatchNorm2d`. It has the same state dict, so checkpoints do not
    know which one trained them. (torch's SyncBatchNorm refuses CPU tensors; this one
    costs one small all_gather per layer forward and one all_reduce backward, on gloo
    and NCCL alike.)
    """

    def forward(self, x: Tensor) -> Tensor:
        if not (self.training and dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1):
            return super().forward(x)
        world, rank = dist.get_world_size(), dist.get_rank()
        c = x.shape[1]
        dims = [d for d in range(x.dim()) if d != 1]
        shape = [1, c] + [1] * (x.dim() - 2)
        xf = x.float()
        n = xf.numel() // c
        if n:
            local_var, local_mean = torch.var_mean(xf, dim=dims, correction=0)  # one fused pass
            local_m2 = local_var * n
        else:  # no rows here: zeros that still lead back to x (an empty gradient)
            local_mean = local_m2 = xf.sum(dims)
        count = torch.full((1,), float(n), device=x.device)
        stats = gather_rows(torch.cat([count, local_mean, local_m2])[None], (1,) * world, rank)
        counts, means, m2s = stats[:, :1], stats[:, 1:1 + c], stats[:, 1 + c:]
        total = counts.sum()
        mean = (counts * means).sum(0) / total
        m2 = (m2s + counts * (means - mean).pow(2)).sum(0)
        var = m2 / total
        if self.track_running_stats:
            with torch.no_grad():
                self.num_batches_tracked.add_(1)
                momentum = (1.0 / float(self.num_batches_tracked) if self.momentum is None else self.momentum)
                unbiased = m2 / (total - 1).clamp(min=1.0)
                self.running_mean.mul_(1 - momentum).add_(mean.detach(), alpha=momentum)
                self.running_var.mul_(1 - momentum).add_(unbiased.detach(), alpha=momentum)
        scale = torch.rsqrt(var + self.eps)
        if self.affine:
            scale = scale * self.weight
            shift = self.bias - mean * scale
        else:
            shift = -mean * scale
        y = torch.addcmul(shift.view(shape), xf, scale.view(shape))  # x * scale + shift, one pass
        return y.to(x.dtype)


@contextlib.contextmanager
def global_batchnorm(module: nn.Module, context: Context | None) -> Iterator[nn.Module]:
    """``module``'s BatchNorm2d layers as `GlobalBatchNorm` for the block (when several ranks train)."""
    changed = []
    if _active(context):
        for m in module.modules():
            if type(m) is nn.BatchNorm2d:
                m.__class__ = GlobalBatchNorm
                changed.append(m)
    try:
        yield module
    finally:
        for m in changed:
            m.__class__ = nn.BatchNorm2d


def data_parallel(module: nn.Module, find_unused_parameters: bool = False) -> nn.Module:
    """``module`` in DistributedDataParallel (it averages gradients over ranks during backward).

    Inputs are moved by the caller (no ``device_ids``: one device per process); buffers are
    not broadcast at every step since `GlobalBatchNorm` keeps them equal on every rank.
    Every parameter must get a gradient at every step, also on a rank whose share of a
    batch is empty (the models see to it), unless ``find_unused_parameters`` (a model that
    never uses some of its parameters, e.g. SAT: DDP then searches the graph at every step).
    """
    import inspect

    from torch.nn.parallel import DistributedDataParallel

    keyword = ("forward_sync_buffers" if "forward_sync_buffers" in inspect.signature(DistributedDataParallel).parameters
               else "broadcast_buffers")  # renamed in torch 2.13; 2.11 and 2.12 know the old name
    return DistributedDataParallel(module, find_unused_parameters=find_unused_parameters, **{keyword: False})

