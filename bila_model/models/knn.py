"""Nearest Neighbor Captioning Module (NNCM): a kNN-LM datastore mixed into the decoder.

The paper (after Khandelwal et al., "Generalization through Memorization") keeps a
datastore of pairs ``(z_{i,t}, y_{i,t+1})`` over the training split, where ``z_{i,t}``
is the input of the last feed-forward layer of the decoder (CAMD) computed from the
reference tokens ``y_{i,1:t}`` (teacher forcing, eval mode) and ``y_{i,t+1}`` is the
next token. At decoding step ``t`` the query ``z_t`` retrieves its ``N_knn = 64``
nearest keys under the squared error ``d``; their values vote with weights
``softmax(-d / T)``, summed per token, which gives ``p_knn``; the output is
``p_total = lambda_knn * p_knn + (1 - lambda_knn) * p_model`` with ``lambda_knn = 0.25``.
(The paper writes ``softmax(k_dist)``; the sign is a typo, since nearer neighbours
must weigh more, and it has no temperature, i.e. ``T = 1``.)

Two faults of the authors' released code are avoided here:

* their datastore stored the model's own greedy predictions as values, so retrieval
  could only echo the model; ours stores the gold next tokens, as the paper defines;
* their faiss index was rebuilt at every decoding step; ours is built once from the
  training split, saved with the run (:meth:`Datastore.save`) and only queried while
  decoding.

Search is exact by default: squared L2 distances by one matrix product per chunk of
keys and ``torch.topk``. Over 100k x 512 keys it is bound by reading the keys (200 MB):
~18 ms for one query and ~90 ms for a batch of 64 (k = 64, one thread of a busy 2-core
machine), so an approximate index, whose recall depends on the data, is only optional.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from bila_sim.files import replacing

FORMAT = "bila-knn-datastore"
FORMAT_VERSION = 1
DEFAULT_CHUNK = 65536
"""Keys scored per matrix product: bounds the score buffer to ``B x 65536`` floats."""
INDEXES = ("exact", "faiss-flat", "faiss-ivf")
FAISS_SERIAL_QUERIES = 256
"""Up to this many queries, faiss searches in one thread (see `Datastore._faiss_search`)."""


class Datastore:
    """Keys ``(N, D)`` float32 and gold next tokens ``(N,)`` int64, searched by squared L2.

    ``index="exact"`` (default) scans all keys; ``"faiss-flat"`` (exact, faiss's kernels)
    and ``"faiss-ivf"`` (approximate: ``ivf_lists`` k-means cells, ``ivf_probe`` of them searched)
    need the optional ``faiss`` package and build their
    index once, on the first search. Whatever the index, the distances of the neighbours
    found are recomputed directly as ``sum((q - k)^2)``: the expansion
    ``|q|^2 - 2 q.k + |k|^2`` used to rank keys cancels in float32 (and faiss may
    report approximate distances), while the ``k`` distances returned feed the softmax.
    """

    def __init__(
        self,
        keys: Tensor,
        values: Tensor,
        vocab_size: int,
        *,
        index: str = "exact",
        chunk_size: int = DEFAULT_CHUNK,
        ivf_lists: int = 1024,
        ivf_probe: int = 16,
    ) -> None:
        if keys.dim() != 2 or keys.shape[0] == 0:
            raise ValueError(f"datastore keys must be a non-empty (N, D) tensor, got shape {tuple(keys.shape)}")
        if values.shape != (keys.shape[0],):
            raise ValueError(f"datastore values must have shape ({keys.shape[0]},), got {tuple(values.shape)}")
        if values.dtype != torch.int64 or keys.dtype != torch.float32:
            raise ValueError(f"datastore wants float32 keys and int64 values, got {keys.dtype} and {values.dtype}")
        if int(values.min()) < 0 or int(values.max()) >= vocab_size:
            raise ValueError(f"datastore values must lie in [0, {vocab_size}), got [{int(values.min())}, "
                             f"{int(values.max())}]")
        if index not in INDEXES:
            raise ValueError(f"unknown datastore index {index!r}: expected one of {', '.join(INDEXES)}")
        if chunk_size < 1:
            raise ValueError(f"chunk_size must be positive, got {chunk_size}")
        self.keys = keys.contiguous()
        self.values = values.contiguous()
        self.vocab_size = int(vocab_size)
        self.index = index
        self.chunk_size = int(chunk_size)
        self.ivf_lists = ivf_lists
        self.ivf_probe = ivf_probe
        # |k|^2 once per datastore, not per query: the per-query cost is then one matmul.
        self.key_sq_norms = self.keys.pow(2).sum(dim=1)
        self._faiss_index = None

    def __len__(self) -> int:
        return self.keys.shape[0]

    @property
    def dim(self) -> int:
        return self.keys.shape[1]

    def to(self, device: torch.device | str) -> Datastore:
        """A copy on ``device`` (e.g. beside a GPU decoder); the norms move with the keys."""
        return Datastore(self.keys.to(device), self.values.to(device), self.vocab_size, index=self.index,
                         chunk_size=self.chunk_size, ivf_lists=self.ivf_lists, ivf_probe=self.ivf_probe)

    def with_index(self, index: str, **options) -> Datastore:
        """The same keys and values (shared, not copied) searched by ``index`` (e.g. ``"faiss-ivf"`` for
        interactive captioning, where exact search is the slow part); ``options``: ``ivf_lists``, ``ivf_probe``."""
        return Datastore(self.keys, self.values, self.vocab_size, index=index, chunk_size=self.chunk_size,
                         **{"ivf_lists": self.ivf_lists, "ivf_probe": self.ivf_probe, **options})

    # -- persistence -------------------------------------------------------------------------

    def save(self, path: str | Path) -> None:
        """Write keys, values and the metadata that :meth:`load` checks, as plain tensors, through a
        temporary file (a run whose ``datastore.pt`` exists counts as finished, so it must be whole)."""
        with replacing(path) as tmp:
            torch.save({
                "format": FORMAT, "version": FORMAT_VERSION, "dim": self.dim, "vocab_size": self.vocab_size,
                "count": len(self), "keys": self.keys.cpu(), "values": self.values.cpu(),
            }, tmp)

    @classmethod
    def load(
        cls,
        path: str | Path,
        *,
        expected_dim: int | None = None,
        expected_vocab_size: int | None = None,
        index: str = "exact",
        chunk_size: int = DEFAULT_CHUNK,
    ) -> Datastore:
        """Read a datastore written by :meth:`save`; ``ValueError`` if it is not one or does not fit.

        ``expected_dim`` / ``expected_vocab_size`` guard against pairing a datastore with a
        decoder or vocabulary other than the one that built it, which would otherwise
        give silently wrong neighbours or out-of-range tokens.
        """
        try:
            blob = torch.load(path, map_location="cpu", weights_only=True)
        except OSError:
            raise
        except Exception as exc:  # torch.load's failure modes on foreign files are many and undocumented
            raise ValueError(f"{path}: not a datastore file ({type(exc).__name__})") from exc
        if not isinstance(blob, dict) or blob.get("format") != FORMAT:
            raise ValueError(f"{path}: not a datastore file (no {FORMAT!r} header)")
        if blob.get("version") != FORMAT_VERSION:
            raise ValueError(f"{path}: datastore format version {blob.get('version')}, expected {FORMAT_VERSION}")
        keys, values = blob.get("keys"), blob.get("values")
        dim, vocab_size, count = blob.get("dim"), blob.get("vocab_size"), blob.get("count")
        if not (isinstance(keys, Tensor) and isinstance(values, Tensor)
                and keys.shape == (count, dim) and values.shape == (count,)):
            raise ValueError(f"{path}: datastore tensors do not match its header (count={count}, dim={dim})")
        if expected_dim is not None and dim != expected_dim:
            raise ValueError(f"{path}: datastore key dim is {dim}, expected {expected_dim}")
        if expected_vocab_size is not None and vocab_size != expected_vocab_size:
            raise ValueError(f"{path}: datastore vocab size is {vocab_size}, expected {expected_vocab_size}")
        return cls(keys, values, vocab_size, index=index, chunk_size=chunk_size)

    # -- search ------------------------------------------------------------------------------

    @torch.no_grad()
    def nearest(self, queries: Tensor, k: int) -> tuple[Tensor, Tensor]:
        """Squared L2 distances ``(B, k')`` ascending and key indices ``(B, k')``, ``k' = min(k, N)``.

        Results come back on the queries' device.
        """
        if queries.dim() != 2 or queries.shape[1] != self.dim:
            raise ValueError(f"queries must have shape (B, {self.dim}), got {tuple(queries.shape)}")
        if k < 1:
            raise ValueError(f"k must be positive, got {k}")
        k = min(k, len(self))
        q = queries.detach().to(self.keys.device, torch.float32)
        idx = self._faiss_search(q, k) if self.index != "exact" else self._exact_search(q, k)
        found = idx >= 0  # faiss IVF reports -1 where its probed cells hold fewer than k
        safe = idx.clamp(min=0)
        neighbours = self.keys.index_select(0, safe.reshape(-1)).view(*safe.shape, self.dim)
        dist = (neighbours - q.unsqueeze(1)).pow(2).sum(dim=-1)
        dist = dist.masked_fill(~found, math.inf)
        dist, order = dist.sort(dim=1)
        return dist.to(queries.device), safe.gather(1, order).to(queries.device)

    def search(self, queries: Tensor, k: int) -> tuple[Tensor, Tensor]:
        """Distances ``(B, k')`` ascending and the neighbours' gold tokens ``(B, k')``."""
        dist, idx = self.nearest(queries, k)
        return dist, self.values.to(idx.device)[idx]

    def log_probs(
        self, queries: Tensor, log_p_model: Tensor, k: int = 64, temperature: float = 1.0, lam: float = 0.25
    ) -> Tensor:
        """``log p_total`` ``(B, V)`` for decoder states ``queries`` and the model's ``log_p_model``.

        Defaults are the paper's (``N_knn = 64``, ``lambda_knn = 0.25``, no temperature so
        ``T = 1``); with ``lam = 0`` the model's distribution is returned without searching.
        """
        if log_p_model.shape != (queries.shape[0], self.vocab_size):
            raise ValueError(f"log_p_model must have shape ({queries.shape[0]}, {self.vocab_size}), "
                             f"got {tuple(log_p_model.shape)}")
        if lam == 0.0:
            return log_p_model
        dist, values = self.search(queries, k)
        p_knn = knn_distribution(dist, values, self.vocab_size, temperature)
        return mix_log_probs(log_p_model, p_knn.to(log_p_model.dtype), lam)

    def _exact_search(self, q: Tensor, k: int) -> Tensor:
        """Indices of the ``k`` smallest ``|k|^2 - 2 q.k`` (``|q|^2`` does not change the ranking).

        Keys are scored a chunk at a time and the running top-k merged with each chunk's,
        so memory stays ``O(B * chunk_size)`` whatever ``N``.
        """
        best_score: Tensor | None = None
        best_idx: Tensor | None = None
        for start in range(0, len(self), self.chunk_size):
            stop = min(start + self.chunk_size, len(self))
            scores = torch.addmm(self.key_sq_norms[start:stop].unsqueeze(0), q, self.keys[start:stop].T,
                                 beta=1.0, alpha=-2.0)
            score, idx = scores.topk(min(k, stop - start), dim=1, largest=False, sorted=False)
            idx = idx + start
            if best_score is not None:
                score, idx = torch.cat([best_score, score], dim=1), torch.cat([best_idx, idx], dim=1)
                if score.shape[1] > k:
                    score, pos = score.topk(k, dim=1, largest=False, sorted=False)
                    idx = idx.gather(1, pos)
            best_score, best_idx = score, idx
        return best_idx

    def _faiss_search(self, q: Tensor, k: int) -> Tensor:
        """faiss's search, in one thread for a decoding step's few queries: its OpenMP regions cost
        more than they give then (several times slower at batch 1 and 32 on a busy 2-core machine)."""
        if self._faiss_index is None:
            self._faiss_index = self._build_faiss()  # the clear ImportError without faiss
        import faiss

        threads = faiss.omp_get_max_threads()
        if q.shape[0] <= FAISS_SERIAL_QUERIES:
            faiss.omp_set_num_threads(1)
        try:
            _, idx = self._faiss_index.search(q.cpu().numpy(), k)
        finally:
            faiss.omp_set_num_threads(threads)
        return torch.from_numpy(idx).to(self.keys.device)

    def _build_faiss(self) -> Any:  # faiss ships no type stubs
        try:
            import faiss
        except ImportError as exc:
            raise ImportError(f"datastore index {self.index!r} needs the optional 'faiss' package "
                              "(pip install faiss-cpu); index='exact' needs nothing more") from exc
        keys = self.keys.cpu().numpy()
        if self.index == "faiss-flat":
            faiss_index = faiss.IndexFlatL2(self.dim)
        else:
            lists = max(1, min(self.ivf_lists, len(self) // 39))  # faiss wants >= 39 training points per cell
            faiss_index = faiss.IndexIVFFlat(faiss.IndexFlatL2(self.dim), self.dim, lists)
            faiss_index.cp.seed = 0  # deterministic k-means
            faiss_index.train(keys)
            faiss_index.nprobe = self.ivf_probe
        faiss_index.add(keys)
        return faiss_index


class DatastoreBuilder:
    """Accumulates (key, gold token) batches over the training split; one concatenation at the end.

    Batches are copied to CPU float32 as they arrive, so a caller may reuse its buffers,
    and concatenated once in :meth:`build` rather than grown per batch (quadratic copying).
    """

    def __init__(self, vocab_size: int, dim: int | None = None) -> None:
        self.vocab_size = int(vocab_size)
        self.dim = dim
        self._keys: list[Tensor] = []
        self._values: list[Tensor] = []

    def __len__(self) -> int:
        return sum(v.shape[0] for v in self._values)

    def add(self, keys: Tensor, values: Tensor) -> None:
        """Add ``keys`` ``(n, D)`` (decoder states z_t) with ``values`` ``(n,)`` (gold tokens y_{t+1}).

        Padding positions must already be dropped by the caller (e.g. ``keys[mask]``).
        """
        if keys.dim() != 2 or values.shape != (keys.shape[0],):
            raise ValueError(f"add wants keys (n, D) and values (n,), got {tuple(keys.shape)} and "
                             f"{tuple(values.shape)}")
        if self.dim is None:
            self.dim = keys.shape[1]
        elif keys.shape[1] != self.dim:
            raise ValueError(f"key dim {keys.shape[1]} differs from the datastore's {self.dim}")
        if values.dtype.is_floating_point or values.dtype == torch.bool:
            raise ValueError(f"values must be integer token ids, got {values.dtype}")
        if values.numel() and (int(values.min()) < 0 or int(values.max()) >= self.vocab_size):
            raise ValueError(f"token ids must lie in [0, {self.vocab_size}), got [{int(values.min())}, "
                             f"{int(values.max())}]")
        self._keys.append(keys.detach().to("cpu", torch.float32, copy=True))
        self._values.append(values.detach().to("cpu", torch.int64, copy=True))

    def build(self, **datastore_options) -> Datastore:
        """The datastore of everything added; the builder's copies are released."""
        if not self._keys:
            raise ValueError("cannot build an empty datastore: nothing was added")
        keys, values = torch.cat(self._keys), torch.cat(self._values)
        self._keys, self._values = [], []
        return Datastore(keys, values, self.vocab_size, **datastore_options)


def knn_distribution(dist: Tensor, values: Tensor, vocab_size: int, temperature: float) -> Tensor:
    """``p_knn`` ``(B, V)``: ``softmax(-dist / T)`` over the ``k`` neighbours, summed per token.

    A token held by several neighbours gets the sum of their weights, so each row sums
    to 1. Infinite distances (neighbours an approximate index did not find) weigh 0.
    """
    if temperature <= 0:
        raise ValueError(f"temperature must be positive, got {temperature}")
    weights = torch.softmax(-dist.float() / temperature, dim=-1)
    return weights.new_zeros(dist.shape[0], vocab_size).scatter_add_(1, values, weights)


def mix_log_probs(log_p_model: Tensor, p_knn: Tensor, lam: float) -> Tensor:
    """``log((1 - lam) p_model + lam p_knn)``, in log space so tiny model probabilities survive.

    ``log(0) = -inf`` for tokens no neighbour holds is fine for ``logaddexp``. ``lam = 0``
    returns ``log_p_model`` itself and ``lam = 1`` returns ``log p_knn``, bit for bit.
    """
    if not 0.0 <= lam <= 1.0:
        raise ValueError(f"lambda must lie in [0, 1], got {lam}")
    if lam == 0.0:
        return log_p_model
    log_p_knn = torch.log(p_knn)
    if lam == 1.0:
        return log_p_knn
    return torch.logaddexp(math.log1p(-lam) + log_p_model, math.log(lam) + log_p_knn)
