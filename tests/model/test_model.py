"""bila_model: a tiny end-to-end run, the overfitting check, datastore keys, decoding, bad input."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
import torch
from inputs import random_inputs

from bila_model.evaluate import evaluate
from bila_model.features import caption_data
from bila_model.inputs import CaptionData, captioner_batch, load_arrays
from bila_model.models import CamConfig, DatastoreBuilder, build_captioner, check_method
from bila_model.models.captioner import CaptionerConfig
from bila_model.models.decode import DecodeOptions, generate
from bila_model.models.regions import roi_pool
from bila_model.runs import RunError, load_cam, load_captioner, load_weights
from bila_model.train import TrainOptions, build_datastore, generalization_loss, train_cam, train_captioner
from bila_model.vocab import BOS, EOS, PAD, Vocabulary
from bila_sim.data.shards import DatasetDir
from bila_sim.errors import BilaError, ConfigError
from bila_sim.language import english_tokens

TINY = CaptionerConfig(vocab_size=12, d_model=48, heads=2, ff=96, dropout=0.0)


def _features(b: int, generator: torch.Generator) -> dict[str, torch.Tensor]:
    return random_inputs(b, generator, box_mask=torch.tensor([[True, True, False]]).repeat(b, 1))


@pytest.fixture(scope="module")
def cap(tiny_data, tiny_cam, tmp_path_factory):
    """An NNFCM captioner trained for one epoch on the session's tiny dataset and CAM: (run folder, summary)."""
    run = tmp_path_factory.mktemp("model") / "cap"
    summary = train_captioner(tiny_data, tiny_cam, run, TrainOptions(epochs=1, batch_size=8), progress=False)
    return run, summary


def test_tiny_end_to_end_run(tiny_cam, cap):
    run, summary = cap
    cam = json.loads((tiny_cam / "metrics.json").read_text())
    assert set(cam) >= {"accuracy", "f1", "auroc", "density", "attention_on_collided", "touch_f1", "type_accuracy",
                        "map", "touch", "type"}  # the supervised mode's metrics and loss terms
    assert summary["epochs"] == 1 and summary["best_epoch"] == 1
    assert (tiny_cam / "curves.png").exists() and (run / "datastore.pt").exists()
    metrics = evaluate(run, "val", progress=False)
    assert {"BLEU-4", "METEOR", "ROUGE-L", "CIDEr-D", "grounded_obstacle_f1", "grounded_order"} <= set(metrics)
    predictions = json.loads((run / "predictions-val-beam1.json").read_text())
    assert len(predictions) == metrics["episodes"] and all(p["references"] for p in predictions)


def test_training_resumes_from_the_last_epoch(tiny_data, tmp_path):
    run = tmp_path / "cam"
    train_cam(tiny_data, run, TrainOptions(epochs=1, batch_size=8), progress=False)
    log = (run / "log.csv").read_text()
    train_cam(tiny_data, run, TrainOptions(epochs=1, batch_size=8), progress=False)
    assert (run / "log.csv").read_text() == log  # nothing left to do: the epoch is not redone
    with pytest.raises(RunError, match="another configuration"):
        train_cam(tiny_data, run, TrainOptions(epochs=2, batch_size=4), progress=False)


def test_a_run_of_another_kind_is_refused(tiny_cam, tmp_path):
    with pytest.raises(RunError, match="is a 'cam' run"):
        load_captioner(tiny_cam)
    with pytest.raises(RunError, match="not a run folder"):
        load_cam(tmp_path)
    assert issubclass(RunError, BilaError) and not issubclass(RunError, ValueError)
    done = subprocess.run([sys.executable, "-m", "bila_model.cli", "evaluate", "--run", str(tiny_cam)],
                          capture_output=True, text=True)
    assert done.returncode == 2 and "is a 'cam' run" in done.stderr and done.stderr.count("\n") == 1
    assert done.stderr.startswith("bila-model: error: ")


def test_datastore_keys_are_the_decoder_states_of_inference(tiny_data, tiny_cam, cap):
    model, vocab, config, store = load_captioner(cap[0])
    cam, _ = load_cam(tiny_cam)
    first = DatasetDir(tiny_data).splits()["caption"]["train"][:1]
    data = caption_data(load_arrays(tiny_data, first, progress=False), cam, first, vocab, "en")
    tokens = torch.tensor(data.tokens[0][0])[None]
    enc = model.encode(captioner_batch(data, np.array([0])))
    with torch.no_grad():
        for t in (1, 3, tokens.shape[1] - 1):
            _, z = model.decode_step(enc, tokens[:, :t])  # what decoding sees after t tokens
            dist, values = store.search(z, 1)
            assert float(dist[0, 0]) < 1e-8 and int(values[0, 0]) == int(tokens[0, t])


def test_the_datastore_encodes_each_batch_once_and_keeps_the_bits_of_one_encoding_per_reference():
    """`build_datastore` encodes a batch's episodes once for all their references; the keys are
    bit for bit those of encoding them again for every reference (its former loop, written out here),
    also where episodes have fewer references and a reference's rows are fewer."""
    generator = torch.Generator().manual_seed(0)
    inputs = _features(5, generator)
    refs = [[[BOS, 4, 5, EOS], [BOS, 6, EOS]], [[BOS, 7, 8, 9, EOS]], [[BOS, 5, EOS], [BOS, 4, 4, 6, EOS]],
            [[BOS, 9, EOS], [BOS, 8, EOS], [BOS, 10, 11, EOS]], [[BOS, 6, 7, EOS]]]
    data = CaptionData(list(range(5)), {k: v.half() if v.is_floating_point() else v for k, v in inputs.items()},
                       [[] for _ in refs], refs)
    torch.manual_seed(0)
    model = build_captioner("nnfcm", TINY).eval()
    store = build_datastore(model, data, batch_size=2)
    builder = DatastoreBuilder(TINY.vocab_size, TINY.d_model)
    with torch.no_grad():
        for start in range(0, 5, 2):
            r = np.arange(start, min(start + 2, 5))
            for ref in range(max(len(refs[i]) for i in r)):
                rows = np.array([i for i in r if ref < len(refs[i])])
                batch = captioner_batch(data, rows, [ref] * len(rows))
                _, z = model.decode(model.encode(batch), batch["tokens"][:, :-1])
                keep = batch["tokens"][:, 1:] != PAD
                builder.add(z[keep], batch["tokens"][:, 1:][keep])
    expected = builder.build()
    assert len(store.values) == sum(len(t) - 1 for episode in refs for t in episode)
    assert torch.equal(store.keys, expected.keys) and torch.equal(store.values, expected.values)


@pytest.mark.parametrize("method", ["nnfcm", "rfcm", "sat"])
def test_the_captioner_overfits_eight_samples(method):
    """Loss near zero on 8 fixed samples, then greedy decoding reproduces their captions."""
    g = torch.Generator().manual_seed(0)
    torch.manual_seed(0)
    batch = _features(8, g)
    captions = [[BOS, *torch.randint(4, 12, (6,), generator=g).tolist(), EOS] for _ in range(8)]
    batch["tokens"] = torch.tensor(captions)
    model = build_captioner(method, TINY)
    optimizer = torch.optim.Adam(model.parameters(), lr=2e-3)
    for _ in range(800 if method == "sat" else 300):  # the LSTM needs more steps than attention
        terms = model(batch)
        optimizer.zero_grad()
        terms["ce"].backward()
        optimizer.step()
    model.eval()
    with torch.no_grad():
        assert float(model(batch)["ce"]) < 0.02
        enc = model.encode(batch)
        for beam in (1, 3):
            decoded = generate(model, enc, DecodeOptions(beam=beam, max_len=10))
            assert decoded == [c[1:-1] for c in captions]


@pytest.mark.parametrize("method", ["nnfcm", "rfcm", "sat"])
def test_a_decoding_step_equals_the_last_position_of_the_full_decoder(method):
    g = torch.Generator().manual_seed(2)
    torch.manual_seed(0)
    model = build_captioner(method, TINY).eval()
    tokens = torch.cat([torch.full((2, 1), BOS), torch.randint(4, 12, (2, 7), generator=g)], dim=1)
    with torch.no_grad():
        enc = model.encode(_features(2, g))
        for t in (1, 4, 8):
            logits, z = model.decode(enc, tokens[:, :t])
            step_logits, step_z = model.decode_step(enc, tokens[:, :t])
            assert torch.allclose(logits[:, -1], step_logits, atol=1e-5) and torch.allclose(z[:, -1], step_z, atol=1e-5)


def test_the_paper_mode_cam_trains_on_the_collision_label_alone(tiny_data, tmp_path):
    metrics = train_cam(tiny_data, tmp_path / "paper", TrainOptions(epochs=1, batch_size=8), progress=False,
                        cam_config=CamConfig(mode="paper"))
    assert {"accuracy", "auroc", "density", "collision"} <= set(metrics)
    assert not {"map", "touch", "type", "touch_f1"} & set(metrics)
    model, config = load_cam(tmp_path / "paper")
    assert config["cam"]["mode"] == "paper" and not hasattr(model, "touch_head")
    with pytest.raises(ConfigError, match="unknown CAM mode 'weak'; valid modes are: supervised, paper"):
        CamConfig(mode="weak")


def test_a_captioner_refuses_a_cam_that_saw_its_test_images(tiny_data, tiny_cam, tmp_path):
    with pytest.raises(ConfigError, match="needs one trained on 'cam_unseen_room'"):
        train_captioner(tiny_data, tiny_cam, tmp_path / "r", TrainOptions(epochs=1), pipeline="unseen_room",
                        progress=False)
    with pytest.raises(ConfigError, match="unknown captioning pipeline 'captions'"):
        train_captioner(tiny_data, tiny_cam, tmp_path / "r", TrainOptions(epochs=1), pipeline="captions",
                        progress=False)
    with pytest.raises(ConfigError, match="nnfcm reads a trained CAM"):
        train_captioner(tiny_data, None, tmp_path / "r", TrainOptions(epochs=1), progress=False)


def test_the_captioner_without_cam_trains_from_the_images_alone(tiny_data, tmp_path):
    run = tmp_path / "no-cam"
    train_captioner(tiny_data, None, run, TrainOptions(epochs=1, batch_size=8), "nnfcm-no-cam", progress=False)
    model, _, config, store = load_captioner(run)
    assert config["cam_run"] is None and store is not None and not model.config.use_cam
    metrics = evaluate(run, "val", progress=False)
    assert 0.0 <= metrics["CIDEr-D"] and metrics["episodes"] > 0


def test_a_caption_run_is_evaluated_on_the_split_with_safe_episodes(tiny_data, cap):
    metrics = evaluate(cap[0], "val", progress=False, pipeline="caption_mixed")
    assert (cap[0] / "metrics-caption_mixed-val-beam1.json").exists()
    assert metrics["episodes"] == len(DatasetDir(tiny_data).splits()["caption_mixed"]["val"])
    with pytest.raises(ConfigError, match="evaluated on caption, caption_mixed only"):
        evaluate(cap[0], "val", progress=False, pipeline="unseen_room")


@pytest.mark.parametrize("method", ["rfcm", "sat"])
def test_a_baseline_trains_and_evaluates_end_to_end(tiny_data, tiny_cam, tmp_path, method):
    run = tmp_path / method
    train_captioner(tiny_data, tiny_cam, run, TrainOptions(epochs=1, batch_size=8), method, progress=False)
    assert not (run / "datastore.pt").exists()  # baselines decode without the NNCM
    model, _, config, store = load_captioner(run)
    assert type(model).__name__ == method.upper() and store is None and config["decode"]["lam"] == 0.0
    metrics = evaluate(run, "val", progress=False)
    assert metrics["knn"] is False and 0.0 <= metrics["CIDEr-D"]


def test_nnfcm_contrasts_the_image_with_text_that_has_not_seen_it():
    """The paper's L_NCE(h_img, h_txt): the text vector depends on the caption only. Pooled from h_mul,
    which sees the image prefix, the loss could be solved by copying the prefix (it fell to 0.003)."""
    g = torch.Generator().manual_seed(3)
    batch = _features(2, g)
    other = dict(batch, features=torch.rand_like(batch["features"]))
    tokens = torch.tensor([[BOS, 5, 6, 7, PAD], [BOS, 8, 9, 10, 11]])
    torch.manual_seed(0)
    model = build_captioner("nnfcm", TINY).eval()
    with torch.no_grad():
        (image_a, text_a), (image_b, text_b) = (model.contrast(model.encode(b), tokens)
                                                for b in (batch, other))
        padded = model.contrast(model.encode(batch), tokens[:1, :4])[1]
    assert torch.equal(text_a, text_b) and not torch.allclose(image_a, image_b)
    assert torch.allclose(padded, text_a[:1], atol=1e-6)  # padding is not part of the caption


def test_weights_of_another_model_version_fail_with_what_to_do(tmp_path):
    """A run trained before the architecture changed (e.g. a CAIE layer gained a feed-forward) is refused
    in one line that names the run, not with torch's list of missing keys."""
    torch.manual_seed(0)
    model = build_captioner("nnfcm", TINY)
    state = {k.replace("ffs.0", "ff"): v for k, v in model.state_dict().items() if "ffs.1" not in k}
    path = tmp_path / "run" / "best.pt"
    with pytest.raises(RunError, match=r"best.pt holds NNFCM weights of another code version .*train it again"):
        load_weights(model, state, path)
    load_weights(model, model.state_dict(), path)  # its own weights load


def test_every_method_reads_the_cam_but_the_ablation_without_it_reads_only_the_images():
    """The same inputs for every method: each output changes with the CAM's map and obstacle heads; the
    "w/o CAM" captioner has none of them (its output changes with the pixels only)."""
    g = torch.Generator().manual_seed(1)
    tokens = torch.tensor([[BOS, 5, 6, 7]] * 2)
    for method in ("nnfcm", "rfcm", "sat", "nnfcm-no-cam"):
        batch = random_inputs(2, g, pixels=method == "nnfcm-no-cam")
        changes = ({"pixels": torch.randint(0, 256, batch["pixels"].shape, generator=g, dtype=torch.uint8)}
                   if method == "nnfcm-no-cam" else {"attention": torch.rand(2, 14, 14, generator=g)})
        torch.manual_seed(0)
        model = build_captioner(method, TINY).eval()
        with torch.no_grad():
            outs = [model.decode(model.encode(b), tokens)[0] for b in (batch, {**batch, **changes})]
        assert not torch.equal(outs[0], outs[1]), method
    with pytest.raises(KeyError):  # it cannot read a CAM's outputs: it has no inputs for them
        model.encode(random_inputs(2, g))


def test_sat_attention_regulariser_counts_the_predicting_steps_whatever_the_padding():
    """A caption's coverage term is the same alone and padded in a batch beside a longer one."""
    g = torch.Generator().manual_seed(3)
    torch.manual_seed(0)
    model = build_captioner("sat", TINY).eval()
    batch = _features(2, g)
    short, long = [BOS, 5, 6, EOS], [BOS, 5, 6, 7, 8, 9, EOS]
    batch["tokens"] = torch.tensor([short + [PAD] * 3, long])
    with torch.no_grad():
        both = float(model(batch)["coverage"])
        alone = [float(model({**{k: v[i:i + 1] for k, v in batch.items() if k != "tokens"},
                              "tokens": torch.tensor([c])})["coverage"]) for i, c in enumerate((short, long))]
    assert both == pytest.approx(sum(alone) / 2, rel=1e-5)


def test_relative_geometry_of_box_pairs():
    from bila_model.models.baselines import relative_geometry

    boxes = torch.tensor([[[0.0, 0.0, 10.0, 10.0], [20.0, 0.0, 40.0, 10.0]]])
    g = relative_geometry(boxes)[0]
    assert g.shape == (2, 2, 4)
    assert torch.allclose(g[0, 1], torch.tensor([math.log(2.5), math.log(1e-3), math.log(2.0), 0.0]))
    assert torch.allclose(g[1, 0, 2:], torch.tensor([math.log(0.5), 0.0]))


def test_a_japanese_captioner_runs_end_to_end(tiny_data, tiny_cam, tmp_path):
    run = tmp_path / "ja"
    train_captioner(tiny_data, tiny_cam, run, TrainOptions(epochs=1, batch_size=8), lang="ja", progress=False)
    vocab = json.loads((run / "vocab.json").read_text(encoding="utf-8"))
    assert any("\u3040" <= ch <= "\u30ff" for token in vocab for ch in token)  # kana tokens
    metrics = evaluate(run, "val", progress=False)
    assert metrics["METEOR"] is None and metrics["CIDEr-D"] >= 0.0  # METEOR is English only
    predictions = json.loads((run / "predictions-val-beam1.json").read_text(encoding="utf-8"))
    assert " " not in predictions[0]["references"][0]  # Japanese references are not space-split


def test_roi_pool_samples_inside_the_box():
    x = torch.arange(14.0).repeat(14, 1)[None, None]  # value = column index
    out = roi_pool(x, torch.tensor([[[16.0, 0.0, 32.0, 112.0]]]), 112)
    assert torch.allclose(out, torch.tensor([[[2.0, 3.0, 2.0, 3.0]]]))


def test_vocabulary_round_trip():
    sentences = [english_tokens("The grasped Rubik's cube will hit the apple.")]
    vocab = Vocabulary.build(sentences)
    ids = vocab.encode(sentences[0] + ["banana"])
    assert ids[0] == BOS and ids[-1] == EOS and 3 in ids  # <unk> for the unseen word
    assert Vocabulary.from_json(vocab.to_json()).tokens == vocab.tokens
    assert vocab.decode(ids[:-2], "en") == "the grasped rubik's cube will hit the apple"


def test_generalization_loss():
    assert generalization_loss(1.1, 1.0) == pytest.approx(10.0)
    assert generalization_loss(0.9, 1.0) < 0


def test_the_trained_cam_guides_placement_in_bila_sim(tiny_cam, tmp_path):
    maps = {}
    for provider in ("cam", "geometric"):
        out = tmp_path / provider
        args = ["--attention", provider] + (["--cam-run", str(tiny_cam)] if provider == "cam" else [])
        done = subprocess.run([sys.executable, "-m", "bila_sim.cli", "generate", "--out", str(out),
                               "--episodes", "2", "--workers", "1", *args], capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        data = DatasetDir(out)
        assert data.manifest["config"]["attention"]["provider"] == provider
        maps[provider] = data.record(0).attention
    assert not np.array_equal(maps["cam"], maps["geometric"])  # the same scene, guided by the learned map


def test_caption_a_stored_episode_and_a_live_scene(tiny_data, cap, tmp_path):
    from bila_model.inference import Captioner
    from bila_sim.world.scene import make_scene

    run = cap[0]
    episode = DatasetDir(tiny_data).splits()["caption"]["test"][0]
    done = subprocess.run([sys.executable, "-m", "bila_model.cli", "caption", "--run", str(run),
                           "--episode", f"{tiny_data}:{episode}", "--out", str(tmp_path / "c.png")],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "p(collision) = " in done.stdout and (tmp_path / "c.png").read_bytes()[:4] == b"\x89PNG"
    captioner = Captioner(run)
    scene = make_scene(5, destination="desk")
    result = captioner.caption_scene(scene, rng=np.random.default_rng(0))
    assert isinstance(result.sentence, str) and 0.0 <= result.p_collision <= 1.0
    assert result.overlay().shape == (224, 224, 3)
    scene.close()
    bad = subprocess.run([sys.executable, "-m", "bila_model.cli", "caption", "--run", str(run),
                          "--episode", f"{tiny_data}:9999"], capture_output=True, text=True)
    assert bad.returncode == 2 and "out of range" in bad.stderr


def test_an_unknown_method_is_refused_before_any_work(tmp_path):
    with pytest.raises(ConfigError, match="valid methods are: nnfcm, "):
        train_captioner(tmp_path / "no-data", tmp_path / "no-cam", tmp_path / "run", TrainOptions(), "bogus")
    assert not (tmp_path / "run").exists()
    with pytest.raises(ConfigError, match="unknown method 'bogus'"):
        check_method("bogus")
    with pytest.raises(ConfigError, match="valid methods are"):
        build_captioner("bogus", TINY)
