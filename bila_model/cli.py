"""The ``bila-model`` command line: train, evaluate, caption, table, base rates, the CAM's report,
early stopping compared.

Every failure the user can fix (a wrong run folder, a dataset of another schema,
an episode out of range, a ``--device`` this machine does not have) prints one line
to stderr and exits with status 2.

``train``, ``evaluate`` and ``caption`` take ``--device auto|cpu|cuda|cuda:N`` (auto:
CUDA when available). ``train`` also runs under torchrun, e.g.
``torchrun --standalone --nproc_per_node 2 -m bila_model.cli train cam ...``: the
processes share each batch (gloo on the CPU, NCCL on GPUs, one per process) and rank 0
writes the run and prints; re-run the same command, with any number of processes, to
resume.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from bila_sim import BilaError, ConfigError, __version__


def _train(args: argparse.Namespace) -> None:
    """Under torchrun every process trains its part of each batch; rank 0 writes the run and prints."""
    from bila_model.distributed import session
    from bila_model.models import CAMLESS_METHODS, CamConfig
    from bila_model.runs import RunError
    from bila_model.train import TrainOptions, train_cam, train_captioner

    options = TrainOptions(epochs=args.epochs, seed=args.seed, stop_on=args.stop_on)
    if args.model == "captioner" and not args.cam and args.method not in CAMLESS_METHODS:
        raise RunError("train captioner needs --cam RUN, a trained CAM run folder")
    cam_config = CamConfig(mode=args.mode)
    start = time.perf_counter()
    with session(args.device) as context:  # a --device that cannot be had fails here, before any work
        if args.model == "cam":
            result = train_cam(args.data, args.out, options, args.limit, device=context.device,
                               cam_config=cam_config, split=args.split)
        else:
            result = train_captioner(args.data, args.cam, args.out, options, args.method, args.lang,
                                     args.limit, device=context.device, pipeline=args.pipeline)
        if not context.is_main:
            return
        where = f"{context.world} processes ({context.backend})" if context.world > 1 else str(context.device)
    print(json.dumps(result, indent=1))
    print(f"trained {args.model} into {args.out} on {where} in {time.perf_counter() - start:.0f} s")


def _evaluate(args: argparse.Namespace) -> None:
    from bila_model.evaluate import evaluate
    from bila_model.metrics import HEADLINE_METRICS

    decode = {k: v for k in ("lam", "temperature", "k") if (v := getattr(args, k)) is not None}
    tag = "-".join([f"beam{args.beam}", *(f"{k}{v:g}" for k, v in decode.items())])
    metrics = evaluate(args.run, args.split, beam=args.beam, data_dir=args.data, decode=decode, tag=tag,
                       device=args.device, pipeline=args.pipeline)
    print(f"{args.run} on {args.pipeline or 'its pipeline'}'s {metrics['split']} ({metrics['episodes']} episodes, "
          f"beam {metrics['beam']}, "
          f"kNN {'on' if metrics['knn'] else 'off'}):")
    print("| metric | value |\n|---|---|")
    for key in (*HEADLINE_METRICS, "grounded_parsed"):
        value = metrics[key]
        print(f"| {key} | {'n/a' if value is None else f'{value:.2f}'} |")
    print(f"decoding took {metrics['decode_seconds']:.1f} s")


def _caption(args: argparse.Namespace) -> None:
    from bila_model.inference import Captioner

    data_dir, sep, index = args.episode.rpartition(":")
    if not sep or not index.isdigit():
        raise ConfigError(f"--episode {args.episode!r}: write it as DIR:K, e.g. data/default:12")
    result = Captioner(args.run, device=args.device).caption_episode(data_dir, int(index))
    print(result.sentence)
    if result.p_collision is not None:
        print(f"p(collision) = {result.p_collision:.3f}")
    if args.out:
        result.save(args.out)
        print(f"wrote {args.out}")


def _table(args: argparse.Namespace) -> None:
    from bila_model.experiments.table import make_table
    from bila_model.experiments.table_spec import TableSpec

    path = make_table(TableSpec(args.data, args.runs, args.out, tuple(args.seeds), args.epochs, args.jobs, args.ray,
                                args.generalisation_seeds))
    print(path.read_text(encoding="utf-8"))
    print(f"wrote {path}")


def _base_rates(args: argparse.Namespace) -> None:
    from bila_model.experiments.base_rates import base_rates, write_base_rates

    result = base_rates(args.data, args.pipeline, args.split, cam_run=args.cam)
    path = write_base_rates(result, args.out)
    print(path.read_text(encoding="utf-8"))
    print(f"wrote {path}, its .json and -reliability.png: {result['episodes']} episodes, "
          f"{result['futures']['episodes']} with rollouts, hard split {result['hard']['size']}")


def _cam_report(args: argparse.Namespace) -> None:
    from bila_model.experiments.cam_report import cam_report, write_cam_report

    path = write_cam_report(cam_report(args.data, args.cam, args.part), args.out)
    print(path.read_text(encoding="utf-8"))
    print(f"wrote {path} and its .json")


def _stopping(args: argparse.Namespace) -> None:
    from bila_model.experiments.stopping import compare_stopping, write_stopping

    path = write_stopping(compare_stopping(args.runs), args.out)
    print(path.read_text(encoding="utf-8"))
    print(f"wrote {path} and its .json")


def _device_option(p: argparse.ArgumentParser) -> None:
    from bila_model.devices import CHOICES

    p.add_argument("--device", default="auto",
                   help=f"{CHOICES}: where the models run (auto: CUDA when available, else the CPU)")


def build_parser() -> argparse.ArgumentParser:
    from bila_model.experiments.table_spec import TableSpec
    from bila_model.models import METHODS, CamConfig
    from bila_model.models.cam import CAM_MODES
    from bila_model.train import CAM_SPLITS, STOP_ON, TrainOptions
    from bila_sim.data import PIPELINES
    from bila_sim.language import codes

    parser = argparse.ArgumentParser(prog="bila-model", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"bila-model {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("train", help="train the collision attention model or a captioner")
    p.add_argument("model", choices=("cam", "captioner"))
    p.add_argument("--data", required=True, help="dataset folder written by bila-sim generate")
    p.add_argument("--out", required=True, help="run folder (re-run the same command to resume)")
    p.add_argument("--cam", help="captioner only: the trained CAM run folder (not read by nnfcm-no-cam)")
    p.add_argument("--mode", default=CamConfig.mode, choices=CAM_MODES,
                   help="CAM only: supervised (map and obstacle heads trained on what is touched) or paper "
                   "(PonNet's unsupervised attention branch)")
    p.add_argument("--split", default=CAM_SPLITS[0], choices=CAM_SPLITS, help="CAM only: the CAM split to train on")
    p.add_argument("--pipeline", default="caption", choices=tuple(PIPELINES),
                   help="captioner only: the captioning split (its CAM must have been trained on the CAM split "
                   "that feeds it: cam for caption and caption_mixed)")
    p.add_argument("--method", default=METHODS[0], choices=METHODS, help="captioner only: which captioner")
    p.add_argument("--lang", default=codes()[0], choices=codes(), help="captioner only: caption language")
    p.add_argument("--seed", type=int, default=TrainOptions.seed)
    p.add_argument("--epochs", type=int, default=TrainOptions.epochs,
                   help="most epochs (early stopping may end sooner)")
    p.add_argument("--stop-on", default=TrainOptions.stop_on, choices=STOP_ON,
                   help="the validation quantity early stopping watches: loss (the training objective) or ce "
                   "(a captioner's cross-entropy alone)")
    p.add_argument("--limit", type=int, help="use only the first N episodes of each split (quick runs)")
    _device_option(p)
    p.set_defaults(func=_train)
    p = sub.add_parser("evaluate", help="decode a split and score it")
    p.add_argument("--run", required=True, help="captioner run folder")
    p.add_argument("--split", default="test", choices=("val", "test"))
    p.add_argument("--beam", type=int, default=1, help="beam size (1: greedy)")
    p.add_argument("--lam", type=float, help="kNN mixing weight lambda (default: the run's; 0 turns kNN off)")
    p.add_argument("--temperature", type=float, help="kNN softmax temperature (default: the run's)")
    p.add_argument("--k", type=int, help="kNN neighbours (default: the run's)")
    p.add_argument("--data", help="dataset folder (default: the one the run was trained on)")
    p.add_argument("--pipeline", help="another captioning split fed by the same CAM split, e.g. caption_mixed "
                   "(with safe episodes) for a caption run (default: the run's own)")
    _device_option(p)
    p.set_defaults(func=_evaluate)
    p = sub.add_parser("table", help="the paper's Table 1: 5 methods x seeds (each seed its own CAM), the paper's "
                       "CAM, base rates, generalisation; chosen on val, tested on test")
    p.add_argument("--data", required=True, help="dataset folder")
    p.add_argument("--runs", default="runs", help="folder of the CAM and captioner runs (NAME-seedS; reused if done)")
    p.add_argument("--out", default="results", help="folder for table1.md/json, sweep.json, base rates, figures")
    p.add_argument("--seeds", type=int, nargs="+", default=list(TableSpec.seeds))
    p.add_argument("--epochs", type=int, default=TableSpec.epochs)
    p.add_argument("--jobs", type=int, default=TableSpec.jobs, help="runs trained at once, one thread each "
                   "(with --ray and no ADDRESS: the local Ray instance's CPUs)")
    p.add_argument("--ray", nargs="?", const="local", metavar="ADDRESS",
                   help="run the training and test-decoding jobs as Ray tasks (1 GPU each on a cluster with GPUs, "
                   "else 1 CPU): with no ADDRESS on a new local Ray instance, else on that cluster (host:port, auto, "
                   "ray://host:10001), whose nodes see --data and --runs at the same paths; needs bila[ray]")
    p.add_argument("--generalisation-seeds", type=int, default=TableSpec.generalisation_seeds, metavar="N",
                   help="train and test the unseen-room, unseen-objects and caption_mixed (collision) rows on the "
                   "first N seeds (0: leave them and their runs out; each seed of them trains two more CAMs)")
    p.set_defaults(func=_table)
    p = sub.add_parser("base-rates", help="score predictors that learn nothing (oracle, templates, the overlap, "
                       "swept-volume and placement-mode rules, the ceiling), on the split and its hard split")
    p.add_argument("--data", required=True, help="dataset folder")
    p.add_argument("--pipeline", default="caption", help="which splits: caption (collisions only), caption_mixed "
                   "(with safe episodes), unseen_room or unseen_objects")
    p.add_argument("--split", default="test", choices=("val", "test"))
    p.add_argument("--out", default="results", help="folder for base-rates-PIPELINE-SPLIT.md/json/-reliability.png")
    p.add_argument("--cam", help="a supervised CAM run: its type head names the perceived overlap rule's obstacles "
                   "(default: an image classifier trained here on the pipeline's training crops)")
    p.set_defaults(func=_base_rates)
    p = sub.add_parser("cam-report", help="CAM runs' collision and localisation metrics beside rules learning nothing")
    p.add_argument("--data", required=True, help="dataset folder")
    p.add_argument("--cam", required=True, nargs="+", help="CAM run folders (trained on the same split)")
    p.add_argument("--part", default="test", choices=("val", "test"))
    p.add_argument("--out", default="results", help="folder for cam-report-SPLIT-PART.md/json")
    p.set_defaults(func=_cam_report)
    p = sub.add_parser("stopping", help="compare runs of one captioner and seed trained with each --stop-on")
    p.add_argument("--runs", required=True, nargs="+", help="finished captioner runs, each evaluated on val")
    p.add_argument("--out", default="results", help="folder for early-stopping.md/json")
    p.set_defaults(func=_stopping)
    p = sub.add_parser("caption", help="caption one stored episode: sentence, p(collision), attention overlay")
    p.add_argument("--run", required=True, help="captioner run folder")
    p.add_argument("--episode", required=True, help="DIR:K, episode K of the dataset in DIR")
    p.add_argument("--out", help="PNG of the attention overlay with the sentence")
    _device_option(p)
    p.set_defaults(func=_caption)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args) or 0
    except BilaError as error:
        if not getattr(error, "bila_from_main", False):  # under torchrun, rank 0 prints what all ranks hit
            print(f"bila-model: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("bila-model: interrupted; re-run the same command to resume from the last epoch", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

