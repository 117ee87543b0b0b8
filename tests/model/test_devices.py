"""``--device``: what each spelling resolves to, the one-line errors, the CPU path; on a GPU, the same runs
on CUDA (the tests marked ``gpu``, skipped without CUDA; ``benchmarks/gpu.sh`` runs them with ``-m gpu``).

A CUDA machine is simulated for the errors that depend on how many GPUs there are, so that they are
tested on every machine; nothing here needs a GPU unless it is marked ``gpu``.
"""

import json
import shutil

import numpy as np
import pytest
import torch
from inputs import random_inputs

from bila_model import cli, devices
from bila_model.inputs import image_batch, image_tensors, load_arrays, scale_images
from bila_model.models import Datastore, build_captioner
from bila_model.models.cam import CollisionAttentionModel
from bila_model.models.captioner import CaptionerConfig
from bila_model.models.decode import DecodeOptions, generate, next_log_probs
from bila_sim import ConfigError, DatasetDir

CUDA = torch.cuda.is_available()
requires_cuda = pytest.mark.skipif(not CUDA, reason="needs a CUDA GPU and a CUDA build of torch")
TINY = CaptionerConfig(vocab_size=12, d_model=48, heads=2, ff=96, dropout=0.0)


def one_line(error: pytest.ExceptionInfo) -> str:
    text = str(error.value)
    assert "\n" not in text
    return text


@pytest.fixture
def no_torchrun(monkeypatch):
    for name in ("LOCAL_RANK", "LOCAL_WORLD_SIZE", "RANK", "WORLD_SIZE"):
        monkeypatch.delenv(name, raising=False)


@pytest.fixture
def one_gpu(monkeypatch, no_torchrun):
    """A machine with one visible GPU, as far as `devices.resolve` can tell."""
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)


def test_cpu_and_auto(no_torchrun):
    assert devices.resolve("cpu") == devices.resolve(" CPU ") == devices.resolve(torch.device("cpu")) == \
        torch.device("cpu")
    expected = torch.device("cuda", 0) if CUDA else torch.device("cpu")
    assert devices.resolve("auto") == devices.resolve(None) == expected


@pytest.mark.parametrize("spec", ["gpu", "cuda:", "cuda:x", "cuda0", "tpu", "cpu:0"])
def test_a_device_of_another_form_is_one_line_naming_the_choices(spec, no_torchrun):
    with pytest.raises(ConfigError) as error:
        devices.resolve(spec)
    assert one_line(error) == f"--device {spec}: expected auto, cpu, cuda or cuda:N (N a GPU index)"


@pytest.mark.skipif(CUDA, reason="this machine has CUDA")
@pytest.mark.parametrize("spec", ["cuda", "cuda:0"])
def test_cuda_without_cuda_says_to_use_the_cpu(spec, no_torchrun):
    with pytest.raises(ConfigError) as error:
        devices.resolve(spec)
    text = one_line(error)
    assert text.startswith(f"--device {spec}: ") and "use --device cpu" in text
    assert ("CPU-only build" in text) == (torch.version.cuda is None)


def test_gpu_indices_and_torchrun_local_ranks(one_gpu, monkeypatch):
    assert devices.resolve("cuda") == devices.resolve("cuda:0") == devices.resolve("auto") == torch.device("cuda", 0)
    with pytest.raises(ConfigError) as error:
        devices.resolve("cuda:3")
    assert "only 1 GPU(s) visible (cuda:0 to cuda:0)" in one_line(error)
    monkeypatch.setenv("LOCAL_RANK", "1")
    monkeypatch.setenv("LOCAL_WORLD_SIZE", "2")
    with pytest.raises(ConfigError) as error:  # two processes on one GPU
        devices.resolve("auto")
    assert "LOCAL_RANK=1 has no GPU of its own (1 visible); run torchrun --nproc_per_node 1" in one_line(error)
    with pytest.raises(ConfigError) as error:  # every process would take GPU 0
        devices.resolve("cuda:0")
    assert "use --device cuda, each process then takes the GPU of its LOCAL_RANK" in one_line(error)
    monkeypatch.setenv("LOCAL_RANK", "0")
    assert devices.resolve("cuda") == torch.device("cuda", 0)


@pytest.mark.skipif(CUDA, reason="this machine has CUDA")
@pytest.mark.parametrize("command", [["train", "cam", "--data", "DATA", "--out", "OUT"],
                                     ["evaluate", "--run", "OUT"], ["caption", "--run", "OUT", "--episode", "DATA:0"]])
def test_the_command_line_refuses_cuda_here_in_one_line_before_any_work(command, tmp_path, capsys, no_torchrun):
    argv = [a.replace("DATA", str(tmp_path / "data")).replace("OUT", str(tmp_path / "run")) for a in command]
    assert cli.main([*argv, "--device", "cuda"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("bila-model: error: --device cuda: ") and err.count("\n") == 1
    assert not (tmp_path / "run").exists()


def test_the_cpu_runs_in_fp32_and_moves_nothing():
    cpu = torch.device("cpu")
    assert devices.precision(cpu) == "fp32"
    with devices.autocast(cpu):
        assert (torch.ones(2, 2) @ torch.ones(2, 2)).dtype == torch.float32
    batch = {"x": torch.ones(2), "n": 3}
    moved = devices.to_device(batch, cpu)
    assert moved["x"] is batch["x"] and moved["n"] == 3
    assert devices.module_device(torch.nn.Linear(2, 2)) == cpu and devices.module_device(torch.nn.ReLU()) == cpu
    assert devices.describe(cpu) == "cpu"
    facts = devices.versions()
    assert facts["torch"] == torch.__version__ and facts["numpy"] == np.__version__ and facts["python"]


def test_images_move_as_bytes_and_are_scaled_where_they_land(tiny_data):
    indices = DatasetDir(tiny_data).splits()["cam"]["val"]
    arrays = load_arrays(tiny_data, indices, progress=False)
    rows = np.arange(len(indices))
    raw = image_batch(arrays, rows)
    assert raw["rgbd"].dtype == torch.uint8 and raw["boxes"].dtype == torch.float32
    scaled = image_tensors(arrays, rows, torch.device("cpu"))
    assert torch.equal(scaled["rgbd"], torch.from_numpy(arrays.rgbd[rows]).float() / 255.0)
    assert all(torch.equal(scale_images(raw)[k], scaled[k]) for k in scaled)
    assert scale_images(scaled)["rgbd"] is scaled["rgbd"]  # floats are left alone


# ---- on a GPU ----------------------------------------------------------------------------------
def _features(b: int, generator: torch.Generator) -> dict[str, torch.Tensor]:
    return {**random_inputs(b, generator, box_mask=torch.tensor([[True, True, False]]).repeat(b, 1)),
            "tokens": torch.tensor([[1, 5, 6, 7, 2]]).repeat(b, 1)}


@pytest.mark.gpu
@requires_cuda
def test_cuda_resolves_and_trains_under_bf16_autocast(no_torchrun):
    cuda = devices.resolve("cuda")
    assert cuda.type == "cuda" and devices.resolve("auto") == cuda and "(" in devices.describe(cuda)
    with devices.autocast(cuda):
        product = torch.ones(4, 4, device=cuda) @ torch.ones(4, 4, device=cuda)
    assert product.dtype == (torch.bfloat16 if devices.precision(cuda) == "bf16" else torch.float32)
    torch.manual_seed(0)
    cam = CollisionAttentionModel()
    x = (torch.rand(4, 4, 112, 112), torch.rand(4, 1, 112, 112), torch.rand(4, 4, 112, 112))
    label = torch.tensor([0, 1, 1, 0])
    losses = []
    for device in (torch.device("cpu"), cuda):
        model = cam.to(device).train()
        with devices.autocast(device):
            loss = model.loss(model(*(t.to(device) for t in x)), label.to(device))
        loss.backward()
        assert loss.dtype == torch.float32 and torch.isfinite(loss)
        losses.append(float(loss))
    assert losses[1] == pytest.approx(losses[0], rel=0.05)  # bf16 against fp32


@pytest.mark.gpu
@requires_cuda
@pytest.mark.parametrize("method", ["nnfcm", "rfcm", "sat"])
def test_decoding_and_the_datastore_on_cuda_match_the_cpu(method):
    cuda = torch.device("cuda", 0)
    g = torch.Generator().manual_seed(0)
    torch.manual_seed(0)
    model = build_captioner(method, TINY).eval()
    batch = _features(3, g)
    keys, values = torch.randn(500, TINY.d_model, generator=g), torch.randint(0, 12, (500,), generator=g)
    store = Datastore(keys, values, 12)
    options = DecodeOptions(beam=2, max_len=8, lam=0.25)
    out = {}
    with torch.no_grad():
        for device in (torch.device("cpu"), cuda):
            m = model.to(device)
            enc = m.encode(devices.to_device(batch, device))
            s = store.to(device)
            tokens = torch.tensor([[1], [1], [1]], device=device)
            out[device.type] = (next_log_probs(m, enc, tokens, options, s).cpu(),
                                s.search(torch.randn(5, TINY.d_model, generator=torch.Generator().manual_seed(1))
                                         .to(device), 8)[1].cpu(),
                                generate(m, enc, options, s))
    assert torch.allclose(out["cpu"][0], out["cuda"][0], atol=1e-4)
    assert torch.equal(out["cpu"][1], out["cuda"][1])
    assert [len(t) <= 7 for t in out["cuda"][2]] == [True] * 3


@pytest.mark.gpu
@requires_cuda
def test_a_cam_and_a_captioner_train_evaluate_and_caption_on_cuda(tiny_data, tmp_path, no_torchrun):
    from bila_model.evaluate import evaluate, load_split, predict
    from bila_model.inference import Captioner
    from bila_model.runs import load_captioner
    from bila_model.train import TrainOptions, train_cam, train_captioner

    options = TrainOptions(epochs=1, batch_size=8)
    cam = tmp_path / "cam"
    metrics = train_cam(tiny_data, cam, options, progress=False, device="cuda")
    assert 0.0 <= metrics["accuracy"] <= 1.0
    (session,) = json.loads((cam / "config.json").read_text())["runtime"]
    assert session["device"].startswith("cuda:0 (") and session["world_size"] == 1 and session["cuda"]
    best = torch.load(cam / "best.pt", weights_only=True)
    assert all(t.device.type == "cpu" for t in best.values())  # loads on a machine without a GPU
    run = tmp_path / "nnfcm"
    train_captioner(tiny_data, cam, run, options, progress=False, device="cuda")
    model, _, _, store = load_captioner(run, torch.device("cuda", 0))
    assert devices.module_device(model).type == "cuda" and store.keys.device.type == "cuda"
    config = json.loads((run / "config.json").read_text())
    vocab = load_captioner(run)[1]
    split = load_split(config, vocab, "val", progress=False, device=torch.device("cuda", 0))
    sentences = predict(model, vocab, split.data, DecodeOptions(**config["decode"]), store, "en")
    assert len(sentences) == len(split.keys) and all(isinstance(s, str) for s in sentences)
    if shutil.which("java"):  # METEOR's scorer needs Java, which a GPU machine may lack
        metrics = evaluate(run, "val", progress=False, device="cuda")
        assert metrics["episodes"] == len(split.keys)
    episode = DatasetDir(tiny_data).splits()["caption"]["test"][0]
    result = Captioner(run, device="cuda").caption_episode(tiny_data, episode)
    assert isinstance(result.sentence, str) and 0.0 <= result.p_collision <= 1.0
