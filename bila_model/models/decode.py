"""Greedy and beam-search decoding, with the NNCM's kNN distribution mixed in at every step.

The encoder runs once per sample (``model.encode``). Each step then runs the decoder
for the newest position only, from a cache of what earlier steps computed
(``model.start_decoding`` / ``model.decode_next``: the memory's attention keys and
values once per sample, the prefix's appended a position at a time); ``incremental=False``
re-runs the decoder over the whole prefix instead (``model.decode_step``), the
reference the cache is tested and benchmarked against. When a datastore is given,
p_knn of the last position's z_t is mixed into the model's distribution (the authors'
code ran the whole CNN again at every step and parsed, then ignored, its beam options).

What decoding skips never changes a token:

* finished samples leave the greedy batch, and finished hypotheses of a beam are not
  searched (their only continuation is <pad>, at no cost);
* greedy decoding searches the datastore only where p_knn could change the argmax: when
  ``(1 - lam) (p_1 - p_2) > lam`` for the model's two most probable tokens, no p_knn can
  lift another token above the first (adaptive retrieval, exact for argmax decoding).

Decoding runs on the device of the encoder's outputs, the datastore's search on the
device of its keys.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch.nn import functional as F

from bila_model.models.captioner import CaptionModel, Encoded, StepCache
from bila_model.models.knn import Datastore
from bila_model.vocab import BOS, EOS, PAD
from bila_sim import ConfigError

SURE_MARGIN = 1e-4
"""Slack on the adaptive-retrieval bound, far above float32 rounding of probabilities, so a row is
skipped only when the bound holds with room to spare."""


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
    return _mixed(F.log_softmax(logits, dim=-1), z, options, datastore)


@torch.no_grad()
def generate(model: CaptionModel, enc: Encoded, options: DecodeOptions, datastore: Datastore | None = None,
             *, incremental: bool = True) -> list[list[int]]:
    """Token ids (without <bos>, up to <eos>) for every sample of ``enc``; ``incremental=False`` re-runs
    the decoder over the whole prefix at every step (the same tokens, slower)."""
    steps = _Cached if incremental else _Prefix
    if options.beam == 1:
        return _greedy(steps(model, enc), enc.memory.shape[0], enc.memory.device, options, datastore)
    return _beam(steps(model, enc.repeat(options.beam)), enc.memory.shape[0], enc.memory.device, options, datastore)


class _Prefix:
    """Decoding steps that re-run the decoder over the whole prefix (`CaptionModel.decode_step`)."""

    def __init__(self, model: CaptionModel, enc: Encoded) -> None:
        self.model, self.enc = model, enc

    def step(self, tokens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Logits (B, V) and z_t (B, d) after ``tokens`` (B, t)."""
        return self.model.decode_step(self.enc, tokens)

    def keep(self, rows: torch.Tensor) -> None:
        """Only these rows go on (the others have finished)."""
        self.enc = Encoded(*(t.index_select(0, rows) for t in
                             (self.enc.memory, self.enc.memory_pad, self.enc.prefix, self.enc.image_vector)))

    def reorder(self, origin: torch.Tensor) -> None:
        """Row i continues hypothesis ``origin[i]`` of the same sample: nothing here depends on the prefix."""


class _Cached(_Prefix):
    """Decoding steps from the model's cache (`CaptionModel.decode_next`): one position per step."""

    def __init__(self, model: CaptionModel, enc: Encoded) -> None:
        super().__init__(model, enc)
        self.cache: StepCache = model.start_decoding(enc)

    def step(self, tokens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.model.decode_next(self.cache, tokens[:, -1], tokens.shape[1] - 1)

    def keep(self, rows: torch.Tensor) -> None:
        self.cache = self.cache.select(rows)

    def reorder(self, origin: torch.Tensor) -> None:
        self.cache.state = {k: v.index_select(0, origin) for k, v in self.cache.state.items()}


def _mixed(log_p: torch.Tensor, z: torch.Tensor, options: DecodeOptions, datastore: Datastore | None,
           rows: torch.Tensor | None = None) -> torch.Tensor:
    """``log_p`` with p_knn mixed into ``rows`` (indices; all rows if None), the others left as they are."""
    if datastore is None or options.lam == 0.0:
        return log_p
    if rows is None:
        return datastore.log_probs(z, log_p, options.k, options.temperature, options.lam)
    if len(rows):
        log_p = log_p.index_copy(0, rows, datastore.log_probs(z[rows], log_p[rows], options.k, options.temperature,
                                                              options.lam))
    return log_p


def _greedy_choice(logits: torch.Tensor, z: torch.Tensor, options: DecodeOptions, datastore: Datastore | None
                   ) -> torch.Tensor:
    """argmax of the mixed distribution (B,), searching only the rows whose argmax p_knn could change."""
    log_p = F.log_softmax(logits, dim=-1)
    if datastore is None or options.lam == 0.0:
        return log_p.argmax(-1)
    top = log_p.topk(2, dim=-1).values.exp()
    unsure = ((1.0 - options.lam) * (top[:, 0] - top[:, 1]) <= options.lam + SURE_MARGIN).nonzero().squeeze(1)
    return _mixed(log_p, z, options, datastore, unsure).argmax(-1)


def _greedy(steps: _Prefix, b: int, device: torch.device, options: DecodeOptions, datastore: Datastore | None
            ) -> list[list[int]]:
    """Argmax decoding; a sample leaves the batch at its first <eos> (or <pad>, which also ends it)."""
    out = torch.full((b, options.max_len), PAD, dtype=torch.long, device=device)
    out[:, 0] = BOS
    tokens, rows = out[:, :1], torch.arange(b, device=device)
    for t in range(1, options.max_len):
        nxt = _greedy_choice(*steps.step(tokens), options, datastore)
        out[rows, t] = nxt
        live = ((nxt != EOS) & (nxt != PAD)).nonzero().squeeze(1)
        if len(live) == 0:
            break
        tokens = torch.cat([tokens, nxt[:, None]], dim=1)
        if len(live) < len(rows):
            tokens, rows = tokens[live], rows[live]
            steps.keep(live)
    return [_strip(row) for row in out[:, 1:].tolist()]


def _beam(steps: _Prefix, b: int, device: torch.device, options: DecodeOptions, datastore: Datastore | None
          ) -> list[list[int]]:
    """Beam search with length-normalised scores; finished hypotheses keep their score."""
    w = options.beam
    tokens = torch.full((b * w, 1), BOS, dtype=torch.long, device=device)
    scores = torch.zeros(b, w, device=device)
    scores[:, 1:] = -torch.inf  # all beams start identical: expand only the first
    finished = torch.zeros(b * w, dtype=torch.bool, device=device)
    offsets = torch.arange(b, device=device)[:, None] * w
    for _ in range(options.max_len - 1):
        logits, z = steps.step(tokens)
        log_p = _mixed(F.log_softmax(logits, dim=-1), z, options, datastore, (~finished).nonzero().squeeze(1))
        v = log_p.shape[-1]
        # A finished hypothesis only extends with <pad> at no cost.
        pad_row = torch.full((v,), -torch.inf, device=device)
        pad_row[PAD] = 0.0
        log_p = torch.where(finished[:, None], pad_row, log_p)
        total = (scores.reshape(-1, 1) + log_p).reshape(b, w * v)
        scores, flat = total.topk(w, dim=-1)
        origin = (flat // v + offsets).reshape(-1)
        nxt = (flat % v).reshape(-1)
        tokens = torch.cat([tokens[origin], nxt[:, None]], dim=1)
        finished = finished[origin] | (nxt == EOS) | (nxt == PAD)
        if finished.all():
            break
        steps.reorder(origin)
    lengths = ((tokens[:, 1:] != PAD) & (tokens[:, 1:] != EOS)).sum(1).clamp(min=1).reshape(b, w).float()
    best = (scores / lengths).argmax(-1) + offsets[:, 0]
    return [_strip(tokens[i, 1:].tolist()) for i in best.tolist()]


@torch.no_grad()
def plain_greedy(model: CaptionModel, enc: Encoded, options: DecodeOptions, datastore: Datastore | None = None
                 ) -> list[list[int]]:
    """Greedy decoding as it was before the cache and adaptive retrieval: every sample steps (and
    searches the datastore) until all have ended, each step re-running the whole prefix. Not used to
    caption: the reference `generate`'s tests and the inference benchmark hold the fast path to."""
    b = enc.memory.shape[0]
    tokens = torch.full((b, 1), BOS, dtype=torch.long, device=enc.memory.device)
    done = torch.zeros(b, dtype=torch.bool, device=enc.memory.device)
    for _ in range(options.max_len - 1):
        nxt = next_log_probs(model, enc, tokens, options, datastore).argmax(-1)
        nxt = torch.where(done, torch.full_like(nxt, PAD), nxt)
        tokens = torch.cat([tokens, nxt[:, None]], dim=1)
        done |= nxt == EOS
        if done.all():
            break
    return [_strip(row) for row in tokens[:, 1:].tolist()]


def _strip(ids: list[int]) -> list[int]:
    out = []
    for i in ids:
        if i in (EOS, PAD):
            break
        out.append(i)
    return out
