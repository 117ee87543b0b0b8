"""Greedy and beam-search decoding, with the NNCM's kNN distribution mixed in at every step.

The encoder runs once per sample (``model.encode``); each step runs the decoder
for the newest position (``model.decode_step``) and, when a datastore is given, mixes
p_knn of the last position's z_t into the model's distribution, for every
hypothesis of the beam (the authors' code ran the whole CNN again at every step
and parsed, then ignored, its beam options). Decoding runs on the device of the
encoder's outputs, the datastore's search on the device of its keys.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch.nn import functional as F

from bila_model.data import BOS, EOS, PAD
from bila_model.models.knn import Datastore
from bila_model.models.nnfcm import CaptionModel, Encoded
from bila_sim import ConfigError


@dataclass(frozen=True)
class DecodeOptions:
    """How a captioner turns encoder outputs into a sentence (stored in a run's config, overridable)."""

    beam: int = 1  # beam width; 1 is greedy decoding
    max_len: int = 48  # longest sentence generated, in tokens
    k: int = 64  # neighbours retrieved per step from the datastore (the paper's N_knn)
    temperature: float = 10.0  # T of p_knn = softmax(-d / T) over the neighbours' distances
    lam: float = 0.25  # lambda_knn, the weight of p_knn in the mix (the paper's); 0 turns kNN off

    def __post_init__(self) -> None:
        if self.beam < 1 or self.max_len < 2 or self.k < 1 or self.temperature <= 0 or not 0 <= self.lam <= 1:
            raise ConfigError(f"bad decoding options {self}: beam, max_len (>= 2), k and temperature must be "
                              "positive and lam in [0, 1]")


def next_log_probs(model: CaptionModel, enc: Encoded, tokens: torch.Tensor, options: DecodeOptions,
                   datastore: Datastore | None) -> torch.Tensor:
    """log p(next token) (B, V) after ``tokens`` (B, t): the model's, mixed with p_knn if given."""
    logits, z = model.decode_step(enc, tokens)
    log_p = F.log_softmax(logits, dim=-1)
    if datastore is None or options.lam == 0.0:
        return log_p
    return datastore.log_probs(z, log_p, options.k, options.temperature, options.lam)


@torch.no_grad()
def generate(model: CaptionModel, enc: Encoded, options: DecodeOptions, datastore: Datastore | None = None
             ) -> list[list[int]]:
    """Token ids (without <bos>, up to <eos>) for every sample of ``enc``."""
    return (_greedy if options.beam == 1 else _beam)(model, enc, options, datastore)


def _greedy(model: CaptionModel, enc: Encoded, options: DecodeOptions, datastore: Datastore | None) -> list[list[int]]:
    b, device = enc.memory.shape[0], enc.memory.device
    tokens = torch.full((b, 1), BOS, dtype=torch.long, device=device)
    done = torch.zeros(b, dtype=torch.bool, device=device)
    for _ in range(options.max_len - 1):
        nxt = next_log_probs(model, enc, tokens, options, datastore).argmax(-1)
        nxt = torch.where(done, torch.full_like(nxt, PAD), nxt)
        tokens = torch.cat([tokens, nxt[:, None]], dim=1)
        done |= nxt == EOS
        if done.all():
            break
    return [_strip(row.tolist()) for row in tokens[:, 1:]]


def _beam(model: CaptionModel, enc: Encoded, options: DecodeOptions, datastore: Datastore | None) -> list[list[int]]:
    """Beam search with length-normalised scores; finished hypotheses keep their score."""
    b, w, device = enc.memory.shape[0], options.beam, enc.memory.device
    big = enc.repeat(w)
    tokens = torch.full((b * w, 1), BOS, dtype=torch.long, device=device)
    scores = torch.zeros(b, w, device=device)
    scores[:, 1:] = -torch.inf  # all beams start identical: expand only the first
    finished = torch.zeros(b * w, dtype=torch.bool, device=device)
    offsets = torch.arange(b, device=device)[:, None] * w
    for _ in range(options.max_len - 1):
        log_p = next_log_probs(model, big, tokens, options, datastore)  # (b*w, V)
        v = log_p.shape[-1]
        # A finished hypothesis only extends with <pad> at no cost.
        pad_row = torch.full((v,), -torch.inf, device=device)
        pad_row[PAD] = 0.0
        log_p = torch.where(finished[:, None], pad_row, log_p)
        total = (scores.reshape(-1, 1) + log_p).reshape(b, w * v)
        scores, flat = total.topk(w, dim=-1)
        origin = flat // v + offsets
        nxt = (flat % v).reshape(-1)
        tokens = torch.cat([tokens[origin.reshape(-1)], nxt[:, None]], dim=1)
        finished = finished[origin.reshape(-1)] | (nxt == EOS) | (nxt == PAD)
        if finished.all():
            break
    lengths = ((tokens[:, 1:] != PAD) & (tokens[:, 1:] != EOS)).sum(1).clamp(min=1).reshape(b, w).float()
    best = (scores / lengths).argmax(-1) + offsets[:, 0]
    return [_strip(tokens[i, 1:].tolist()) for i in best.tolist()]


def _strip(ids: list[int]) -> list[int]:
    out = []
    for i in ids:
        if i in (EOS, PAD):
            break
        out.append(i)
    return out
