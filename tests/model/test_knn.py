"""NNCM datastore: search, p_knn and mixing against brute-force references; persistence; errors."""

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from bila_model.models.knn import Datastore, DatastoreBuilder, knn_distribution, mix_log_probs

B, N, D, V = 3, 500, 16, 50
SEEDS = (0, 1, 2, 3)
TOL = {"rtol": 1e-5, "atol": 1e-5}


def _data(seed: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Keys, gold tokens, queries and model log-probabilities, fixed by ``seed``."""
    gen = torch.Generator().manual_seed(seed)
    keys = torch.randn(N, D, generator=gen)
    values = torch.randint(0, V, (N,), generator=gen)
    queries = torch.randn(B, D, generator=gen)
    log_p_model = torch.log_softmax(torch.randn(B, V, generator=gen) * 3, dim=1)
    return keys, values, queries, log_p_model


def _brute_neighbours(keys: np.ndarray, queries: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Distances and indices of the ``k`` nearest keys, by an explicit loop over every key."""
    all_dist, all_idx = [], []
    for q in queries.astype(np.float64):
        scored = []
        for i, key in enumerate(keys.astype(np.float64)):
            scored.append((float(np.sum((q - key) ** 2)), i))
        scored.sort()
        scored = scored[:k]
        all_dist.append([d for d, _ in scored])
        all_idx.append([i for _, i in scored])
    return np.array(all_dist), np.array(all_idx)


def _brute_p_knn(dist: np.ndarray, tokens: np.ndarray, temperature: float) -> np.ndarray:
    """``softmax(-d / T)`` with numpy, accumulated per token in a dict."""
    out = np.zeros((dist.shape[0], V))
    for row, (d, toks) in enumerate(zip(dist, tokens, strict=True)):
        logits = -d / temperature
        weights = np.exp(logits - logits.max())
        weights /= weights.sum()
        acc: dict[int, float] = {}
        for w, tok in zip(weights, toks, strict=True):
            acc[int(tok)] = acc.get(int(tok), 0.0) + float(w)
        for tok, w in acc.items():
            out[row, tok] = w
    return out


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("k", [8, N + 100])
def test_search_matches_brute_force(seed: int, k: int) -> None:
    keys, values, queries, _ = _data(seed)
    store = Datastore(keys, values, V)
    ref_dist, ref_idx = _brute_neighbours(keys.numpy(), queries.numpy(), k)
    dist, idx = store.nearest(queries, k)
    assert dist.shape == idx.shape == (B, min(k, N))
    np.testing.assert_array_equal(idx.numpy(), ref_idx)
    np.testing.assert_allclose(dist.numpy(), ref_dist, **TOL)
    dist2, tokens = store.search(queries, k)
    assert torch.equal(dist2, dist)
    np.testing.assert_array_equal(tokens.numpy(), values.numpy()[ref_idx])


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("k", [8, N + 100])
@pytest.mark.parametrize("temperature", [1.0, 10.0])
def test_distribution_and_mixing_match_brute_force(seed: int, k: int, temperature: float) -> None:
    keys, values, queries, log_p_model = _data(seed)
    store = Datastore(keys, values, V)
    ref_dist, ref_idx = _brute_neighbours(keys.numpy(), queries.numpy(), k)
    ref_p_knn = _brute_p_knn(ref_dist, values.numpy()[ref_idx], temperature)

    p_knn = knn_distribution(*store.search(queries, k), V, temperature)
    np.testing.assert_allclose(p_knn.numpy(), ref_p_knn, **TOL)
    np.testing.assert_allclose(p_knn.sum(dim=1).numpy(), np.ones(B), **TOL)

    lam = 0.25
    ref_total = (1 - lam) * np.exp(log_p_model.numpy().astype(np.float64)) + lam * ref_p_knn
    mixed = store.log_probs(queries, log_p_model, k=k, temperature=temperature, lam=lam)
    np.testing.assert_allclose(np.exp(mixed.numpy()), ref_total, **TOL)
    np.testing.assert_allclose(mixed.numpy(), np.log(ref_total), **TOL)
    np.testing.assert_allclose(mixed.exp().sum(dim=1).numpy(), np.ones(B), **TOL)


@pytest.mark.parametrize("chunk_size", [1, 7, 64, N - 1, N, 4 * N])
def test_chunked_search_equals_unchunked(chunk_size: int) -> None:
    keys, values, queries, _ = _data(5)
    whole = Datastore(keys, values, V, chunk_size=len(keys))
    chunked = Datastore(keys, values, V, chunk_size=chunk_size)
    for k in (1, 8, 64, N):
        dist, idx = whole.nearest(queries, k)
        dist_c, idx_c = chunked.nearest(queries, k)
        assert torch.equal(idx_c, idx)
        assert torch.equal(dist_c, dist)


def test_duplicate_tokens_accumulate() -> None:
    dist = torch.tensor([[0.0, 0.0, 50.0]])
    tokens = torch.tensor([[3, 3, 4]])
    p = knn_distribution(dist, tokens, 6, temperature=1.0)
    assert p[0, 3] == pytest.approx(1.0, abs=1e-6) and p[0, 4] < 1e-20
    assert p.sum() == pytest.approx(1.0)


def test_lambda_edges() -> None:
    _, _, _, log_p_model = _data(0)
    p_knn = torch.zeros(B, V)
    p_knn[:, 7] = 0.75
    p_knn[:, 9] = 0.25
    assert mix_log_probs(log_p_model, p_knn, 0.0) is log_p_model
    at_one = mix_log_probs(log_p_model, p_knn, 1.0)
    assert torch.equal(at_one, torch.log(p_knn))
    assert torch.isinf(at_one[:, 0]).all()  # tokens no neighbour holds: log 0
    between = mix_log_probs(log_p_model, p_knn, 0.5)
    assert torch.isfinite(between).all()
    torch.testing.assert_close(between.exp().sum(dim=1), torch.ones(B))


def test_mixing_keeps_impossible_tokens_impossible() -> None:
    log_p_model = torch.log(torch.tensor([[0.5, 0.5, 0.0]]))
    p_knn = torch.tensor([[1.0, 0.0, 0.0]])
    mixed = mix_log_probs(log_p_model, p_knn, 0.25)
    assert not torch.isnan(mixed).any()
    assert mixed[0, 2] == -torch.inf
    torch.testing.assert_close(mixed.exp(), torch.tensor([[0.625, 0.375, 0.0]]))


def test_lambda_zero_skips_search() -> None:
    keys, values, queries, log_p_model = _data(0)
    assert Datastore(keys, values, V).log_probs(queries, log_p_model, lam=0.0) is log_p_model


def test_builder_concatenates_batches_and_copies_them() -> None:
    keys, values, queries, _ = _data(1)
    builder = DatastoreBuilder(V)
    buffer = torch.empty(100, D)
    for start in range(0, N, 100):
        buffer.copy_(keys[start:start + 100])
        builder.add(buffer, values[start:start + 100].to(torch.int32))
    assert len(builder) == N
    store = builder.build()
    assert torch.equal(store.keys, keys) and torch.equal(store.values, values)
    assert store.values.dtype == torch.int64 and store.dim == D and len(store) == N


def test_builder_rejects_bad_batches() -> None:
    builder = DatastoreBuilder(V)
    with pytest.raises(ValueError, match="empty"):
        builder.build()
    builder.add(torch.zeros(2, D), torch.tensor([0, 1]))
    with pytest.raises(ValueError, match="dim"):
        builder.add(torch.zeros(2, D + 1), torch.tensor([0, 1]))
    with pytest.raises(ValueError, match="lie in"):
        builder.add(torch.zeros(2, D), torch.tensor([0, V]))
    with pytest.raises(ValueError, match="integer"):
        builder.add(torch.zeros(2, D), torch.tensor([0.0, 1.0]))
    with pytest.raises(ValueError, match="shape|want"):
        builder.add(torch.zeros(2, D), torch.tensor([0, 1, 2]))


def test_save_load_round_trip(tmp_path: Path) -> None:
    keys, values, queries, log_p_model = _data(2)
    store = Datastore(keys, values, V)
    path = tmp_path / "datastore.pt"
    store.save(path)
    loaded = Datastore.load(path, expected_dim=D, expected_vocab_size=V)
    assert torch.equal(loaded.keys, keys) and torch.equal(loaded.values, values)
    assert loaded.vocab_size == V and loaded.dim == D
    assert torch.equal(loaded.key_sq_norms, store.key_sq_norms)
    assert torch.equal(loaded.log_probs(queries, log_p_model), store.log_probs(queries, log_p_model))
    moved = loaded.to("cpu")
    assert torch.equal(moved.search(queries, 8)[1], store.search(queries, 8)[1])


def test_load_rejects_what_is_not_a_fitting_datastore(tmp_path: Path) -> None:
    store = Datastore(*_data(3)[:2], V)
    good = tmp_path / "good.pt"
    store.save(good)
    text = tmp_path / "text.pt"
    text.write_text("not a datastore\n")
    empty = tmp_path / "empty.pt"
    empty.write_bytes(b"")
    other = tmp_path / "weights.pt"
    torch.save({"weight": torch.zeros(3)}, other)
    blob = torch.load(good, weights_only=True)
    old = tmp_path / "old.pt"
    torch.save({**blob, "version": 0}, old)
    lying = tmp_path / "lying.pt"
    torch.save({**blob, "count": N + 1}, lying)

    cases = [
        (text, {}, "not a datastore"), (empty, {}, "not a datastore"), (other, {}, "not a datastore"),
        (old, {}, "version"), (lying, {}, "header"),
        (good, {"expected_dim": D + 1}, "dim"), (good, {"expected_vocab_size": V + 1}, "vocab"),
    ]
    for path, kwargs, message in cases:
        with pytest.raises(ValueError, match=message) as info:
            Datastore.load(path, **kwargs)
        assert "\n" not in str(info.value)
    with pytest.raises(FileNotFoundError):
        Datastore.load(tmp_path / "missing.pt")


def test_rejects_bad_queries_and_options() -> None:
    keys, values, queries, log_p_model = _data(0)
    store = Datastore(keys, values, V)
    with pytest.raises(ValueError, match="queries"):
        store.search(queries[:, :-1], 4)
    with pytest.raises(ValueError, match="k must"):
        store.search(queries, 0)
    with pytest.raises(ValueError, match="log_p_model"):
        store.log_probs(queries, log_p_model[:, :-1])
    with pytest.raises(ValueError, match="temperature"):
        knn_distribution(*store.search(queries, 4), V, 0.0)
    with pytest.raises(ValueError, match="lambda"):
        mix_log_probs(log_p_model, log_p_model.exp(), 1.5)
    with pytest.raises(ValueError, match="index"):
        Datastore(keys, values, V, index="annoy")
    with pytest.raises(ValueError, match="lie in"):
        Datastore(keys, values, int(values.max()))


def test_faiss_missing_is_a_clear_import_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "faiss", None)  # makes `import faiss` raise ImportError
    keys, values, queries, _ = _data(0)
    store = Datastore(keys, values, V, index="faiss-ivf")
    with pytest.raises(ImportError, match="optional 'faiss' package"):
        store.search(queries, 4)


def test_faiss_flat_matches_exact() -> None:
    pytest.importorskip("faiss")
    keys, values, queries, _ = _data(4)
    dist, idx = Datastore(keys, values, V).nearest(queries, 8)
    dist_f, idx_f = Datastore(keys, values, V, index="faiss-flat").nearest(queries, 8)
    assert torch.equal(idx_f, idx)
    torch.testing.assert_close(dist_f, dist)


def test_faiss_ivf_finds_the_exact_neighbours_of_clustered_keys() -> None:
    pytest.importorskip("faiss")
    g = torch.Generator().manual_seed(3)
    centres = torch.randn(20, 16, generator=g) * 10
    keys = (centres.repeat_interleave(100, 0) + torch.randn(2000, 16, generator=g)).contiguous()
    values = torch.randint(0, V, (2000,), generator=g)
    queries = keys[::97] + 0.1 * torch.randn(len(keys[::97]), 16, generator=g)
    exact = Datastore(keys, values, V).nearest(queries, 8)
    approx = Datastore(keys, values, V, index="faiss-ivf", ivf_lists=20, ivf_probe=4).nearest(queries, 8)
    assert torch.equal(exact[1], approx[1]) and torch.allclose(exact[0], approx[0])


@pytest.mark.parametrize("chunk_size", [7, 64, 333])
def test_search_over_repeated_keys_finds_the_nearest_distances(chunk_size: int) -> None:
    """Many keys at equal distances, tied across chunks: the distances found are the k smallest, whichever
    of the tied keys they belong to, and no key is counted twice."""
    g = torch.Generator().manual_seed(7)
    distinct = torch.randn(40, D, generator=g)
    keys = distinct[torch.randint(0, 40, (N,), generator=g)]
    values = torch.randint(0, V, (N,), generator=g)
    queries = torch.cat([distinct[:2], torch.randn(2, D, generator=g)])
    ref_dist, _ = _brute_neighbours(keys.numpy(), queries.numpy(), 64)
    dist, idx = Datastore(keys, values, V, chunk_size=chunk_size).nearest(queries, 64)
    np.testing.assert_allclose(dist.numpy(), ref_dist, **TOL)
    assert all(len(set(row)) == 64 for row in idx.tolist())  # 64 different keys, none counted twice
