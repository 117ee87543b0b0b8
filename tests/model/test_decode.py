"""Decoding: the cached step equals the full-prefix step, and everything decoding skips (finished samples,
finished hypotheses, searches that cannot change the argmax) leaves the tokens as the plain algorithm's."""

import pytest
import torch
from inputs import random_inputs
from torch.nn import functional as F

from bila_model.models import build_captioner
from bila_model.models.captioner import CaptionerConfig
from bila_model.models.decode import DecodeOptions, _greedy_choice, generate, plain_greedy
from bila_model.models.knn import Datastore
from bila_model.vocab import BOS

V = 12
TINY = CaptionerConfig(vocab_size=V, d_model=48, heads=2, ff=96, dropout=0.0)
METHODS = ("nnfcm", "rfcm", "sat")


def _features(b: int, generator: torch.Generator) -> dict[str, torch.Tensor]:
    """Random CAM outputs for ``b`` episodes, with obstacle slots that are padding in some of them (features
    of a large spread, so that a random model's captions differ between episodes)."""
    return random_inputs(b, generator, box_mask=torch.rand(b, 3, generator=generator) < 0.6, spread=10.0)


def _model(method: str):
    """A random tiny captioner in eval mode, its weight matrices doubled: its captions end at different
    steps, and its distributions range from flat to peaked (sure steps, which adaptive retrieval skips);
    initialised with a seed for which every method's captions end at different steps."""
    torch.manual_seed(1)
    model = build_captioner(method, TINY).eval()
    with torch.no_grad():
        for weight in model.parameters():
            if weight.dim() >= 2:
                weight.mul_(2.0)
    return model


def _store(seed: int = 3, n: int = 400) -> Datastore:
    g = torch.Generator().manual_seed(seed)
    return Datastore(torch.randn(n, TINY.d_model, generator=g), torch.randint(0, V, (n,), generator=g), V)


@pytest.mark.parametrize("method", METHODS)
def test_a_cached_step_equals_the_full_prefix_step(method):
    g = torch.Generator().manual_seed(1)
    model = _model(method)
    tokens = torch.cat([torch.full((4, 1), BOS), torch.randint(4, V, (4, 9), generator=g)], dim=1)
    with torch.no_grad():
        enc = model.encode(_features(4, g))
        cache = model.start_decoding(enc)
        for t in range(1, tokens.shape[1] + 1):
            logits, z = model.decode_next(cache, tokens[:, t - 1], t - 1)
            ref_logits, ref_z = model.decode_step(enc, tokens[:, :t])
            torch.testing.assert_close(logits, ref_logits, atol=1e-5, rtol=1e-5)
            torch.testing.assert_close(z, ref_z, atol=1e-5, rtol=1e-5)
            if t == 5:  # a cache that follows a beam's reordering and a batch that loses rows stays right
                order = torch.tensor([2, 0, 0, 3])
                tokens, cache = tokens[order], cache.select(order)
                enc = type(enc)(*(x[order] for x in (enc.memory, enc.memory_pad, enc.prefix, enc.image_vector)))


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("beam", [1, 3])
@pytest.mark.parametrize("knn", [False, True])
def test_cached_decoding_gives_the_tokens_of_full_prefix_decoding(method, beam, knn):
    g = torch.Generator().manual_seed(2)
    model = _model(method)
    options = DecodeOptions(beam=beam, max_len=12, lam=0.25 if knn else 0.0)
    with torch.no_grad():
        enc = model.encode(_features(8, g))
        cached = generate(model, enc, options, _store() if knn else None)
        full = generate(model, enc, options, _store() if knn else None, incremental=False)
    assert cached == full
    assert len({len(c) for c in cached}) > 1  # samples end at different steps: rows leave the batch


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("lam", [0.0, 0.1, 0.25, 0.5])
def test_greedy_decoding_equals_the_plain_algorithm(method, lam):
    g = torch.Generator().manual_seed(4)
    model = _model(method)
    options = DecodeOptions(max_len=14, lam=lam)
    store = _store(5)
    with torch.no_grad():
        enc = model.encode(_features(8, g))
        assert generate(model, enc, options, store) == plain_greedy(model, enc, options, store)


@pytest.mark.parametrize("lam", [0.1, 0.25, 0.5, 0.75])
def test_adaptive_retrieval_keeps_the_argmax_of_the_mixed_distribution(lam):
    """Rows of every sharpness, against the adversary of the bound: all neighbours vote for the runner-up."""
    g = torch.Generator().manual_seed(6)
    b, d = 400, 8
    logits = torch.randn(b, V, generator=g) * torch.linspace(0.1, 12.0, b)[:, None]
    second = F.log_softmax(logits, -1).topk(2, dim=-1).indices[:, 1]
    z = torch.randn(b, d, generator=g)
    skipped = 0
    for values in (second, torch.randint(0, V, (b,), generator=g)):
        # keys at the queries themselves: each row's neighbours hold its `values`
        store = Datastore(torch.cat([z, z + 1e-3]), torch.cat([values, values]), V)
        options = DecodeOptions(lam=lam, k=2, temperature=1.0)
        full = store.log_probs(z, F.log_softmax(logits, -1), options.k, options.temperature, lam).argmax(-1)
        assert torch.equal(_greedy_choice(logits, z, options, store), full)
        p = F.softmax(logits, -1).topk(2, dim=-1).values
        skipped += int(((1 - lam) * (p[:, 0] - p[:, 1]) > lam + 1e-4).sum())
    assert skipped > 0 or lam >= 0.5  # the bound skips sure rows where it can hold at all
