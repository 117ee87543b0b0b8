"""What every captioner shares (NNFCM, RFCM, SAT): its configuration, the `CaptionModel` interface that
training, the datastore and decoding program against, what encoding hands to decoding, and the loss.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Protocol

import torch
from torch.nn import functional as F

from bila_model.vocab import MAX_TOKENS, PAD

if TYPE_CHECKING:  # only the type: a shard's methods do the collectives
    from bila_model.distributed import Shard


@dataclass(frozen=True)
class CaptionerConfig:
    """A captioner's architecture and loss weights (stored in a captioner run's config)."""

    vocab_size: int  # tokens of the training split's vocabulary, specials included
    feature_channels: int = 64  # channels of the frozen CAM's feature maps (`CamConfig.channels`)
    d_model: int = 128  # width of every token and of the kNN keys
    heads: int = 4  # attention heads per layer
    ff: int = 256  # hidden size of each feed-forward block
    n_encoder: int = 2  # CAIE layers (the paper's N_I)
    n_decoder: int = 2  # CAMD layers (the paper's N_d)
    max_len: int = MAX_TOKENS  # positions of the text embedding (longest caption, with <bos> / <eos>)
    dropout: float = 0.1
    use_cam: bool = True  # False: the "w/o CAM" ablation, tokens from the images, no CAM at all
    lambda_ce: float = 0.9  # weight of the cross-entropy in the loss (the paper's)
    lambda_nce: float = 5.0  # weight of the symmetric InfoNCE in the loss (the paper's)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class Encoded:
    """The encoder's output for a batch: computed once per sample, reused at every decoding step."""

    memory: torch.Tensor
    memory_pad: torch.Tensor
    prefix: torch.Tensor
    image_vector: torch.Tensor

    def repeat(self, n: int) -> Encoded:
        """Each sample ``n`` times (for beam search)."""
        return Encoded(*(t.repeat_interleave(n, dim=0) for t in
                         (self.memory, self.memory_pad, self.prefix, self.image_vector)))


@dataclass
class StepCache:
    """What incremental decoding carries from one step to the next (`CaptionModel.start_decoding`), all
    batch-first: ``fixed`` is per sample (the memory's attention keys and values, computed once), ``state``
    grows or changes with the prefix (its keys and values, an LSTM's state) and follows a beam's reordering."""

    fixed: dict[str, torch.Tensor]
    state: dict[str, torch.Tensor]

    def select(self, rows: torch.Tensor) -> StepCache:
        """Only ``rows`` (indices), e.g. the hypotheses still unfinished."""
        return StepCache({k: v.index_select(0, rows) for k, v in self.fixed.items()},
                         {k: v.index_select(0, rows) for k, v in self.state.items()})


class CaptionModel(Protocol):
    """What training, decoding and evaluation need of a captioner (NNFCM, RFCM, SAT)."""

    config: CaptionerConfig

    def encode(self, inputs: dict[str, torch.Tensor]) -> Encoded:
        """The encoder's output for a batch of `VisualTokens` inputs (and anything else, e.g. ``tokens``)."""
        ...

    def decode(self, enc: Encoded, tokens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Logits (B, T, V) and the states the datastore keys on (B, T, d)."""
        ...

    def decode_step(self, enc: Encoded, tokens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Logits (B, V) and datastore states (B, d) of the last position only (for decoding)."""
        ...

    def start_decoding(self, enc: Encoded) -> StepCache:
        """The cache `decode_next` starts from: what every step reuses, computed once."""
        ...

    def decode_next(self, cache: StepCache, token: torch.Tensor, position: int) -> tuple[torch.Tensor, torch.Tensor]:
        """`decode_step`'s logits (B, V) and states (B, d) after appending ``token`` (B,) at text
        ``position`` (<bos> is 0) to the prefix ``cache`` holds, computing that position only (eval mode:
        no dropout); updates ``cache.state``."""
        ...

    def __call__(self, batch: dict[str, torch.Tensor], shard: Shard | None = None) -> dict[str, torch.Tensor]:
        """Teacher-forced loss terms ("loss" and its parts); with ``shard``, this rank's shares."""
        ...


def token_cross_entropy(logits: torch.Tensor, gold: torch.Tensor, shard: Shard | None = None) -> torch.Tensor:
    """Mean cross-entropy of logits (B, T, V) against gold next tokens (B, T), padding ignored.

    With ``shard``: this rank's share of the mean over the tokens of the whole global batch.
    """
    logits, gold = logits.reshape(-1, logits.shape[-1]), gold.reshape(-1)
    if shard is None:
        return F.cross_entropy(logits, gold, ignore_index=PAD)
    total = F.cross_entropy(logits, gold, ignore_index=PAD, reduction="sum")
    return shard.share(total, (gold != PAD).sum())
