"""The ``bila-model`` command line: train, evaluate, caption.

Every failure the user can fix (a wrong run folder, a dataset of another schema,
an episode out of range) prints one line to stderr and exits with status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from bila_sim import BilaError, ConfigError


def _train(args: argparse.Namespace) -> None:
    from bila_model.runs import RunError
    from bila_model.train import TrainOptions, train_cam, train_captioner

    options = TrainOptions(epochs=args.epochs, seed=args.seed)
    start = time.perf_counter()
    if args.model == "cam":
        result = train_cam(args.data, args.out, options, args.limit)
    else:
        if not args.cam:
            raise RunError("train captioner needs --cam RUN, a trained CAM run folder")
        result = train_captioner(args.data, args.cam, args.out, options, args.method, args.lang,
                                          args.limit)
    print(json.dumps(result, indent=1))
    print(f"trained {args.model} into {args.out} in {time.perf_counter() - start:.0f} s")


def _evaluate(args: argparse.Namespace) -> None:
    from bila_model.evaluate import evaluate

    decode = {k: v for k in ("lam", "temperature", "k") if (v := getattr(args, k)) is not None}
    tag = "-".join([f"beam{args.beam}", *(f"{k}{v:g}" for k, v in decode.items())])
    metrics = evaluate(args.run, args.split, beam=args.beam, data_dir=args.data, decode=decode, tag=tag)
    print(f"{args.run} on {metrics['split']} ({metrics['episodes']} episodes, beam {metrics['beam']}, "
          f"kNN {'on' if metrics['knn'] else 'off'}):")
    print("| metric | value |\n|---|---|")
    for key in ("BLEU-4", "METEOR", "ROUGE-L", "CIDEr-D", "grounded_object", "grounded_outcome",
                "grounded_collision"):
        value = metrics[key]
        print(f"| {key} | {'n/a' if value is None else f'{value:.2f}'} |")
    print(f"decoding took {metrics['decode_seconds']:.1f} s")


def _caption(args: argparse.Namespace) -> None:
    from bila_model.inference import Captioner

    data_dir, sep, index = args.episode.rpartition(":")
    if not sep or not index.isdigit():
        raise ConfigError(f"--episode {args.episode!r}: write it as DIR:K, e.g. data/default:12")
    result = Captioner(args.run).caption_episode(data_dir, int(index))
    print(result.sentence)
    print(f"p(collision) = {result.p_collision:.3f}")
    if args.out:
        result.save(args.out)
        print(f"wrote {args.out}")


def _table(args: argparse.Namespace) -> None:
    from bila_model.experiments.table import TableSpec, make_table

    path = make_table(TableSpec(args.data, args.cam, args.runs, args.out, tuple(args.seeds), args.epochs, args.jobs))
    print(path.read_text(encoding="utf-8"))
    print(f"wrote {path}")


def build_parser() -> argparse.ArgumentParser:
    from bila_model.experiments.table import TableSpec
    from bila_model.models import METHODS
    from bila_model.train import TrainOptions
    from bila_sim.language import LANGS

    parser = argparse.ArgumentParser(prog="bila-model", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("train", help="train the collision attention model or a captioner")
    p.add_argument("model", choices=("cam", "captioner"))
    p.add_argument("--data", required=True, help="dataset folder written by bila-sim generate")
    p.add_argument("--out", required=True, help="run folder (re-run the same command to resume)")
    p.add_argument("--cam", help="captioner only: the trained CAM run folder")
    p.add_argument("--method", default=METHODS[0], choices=METHODS, help="captioner only: which captioner")
    p.add_argument("--lang", default=LANGS[0], choices=LANGS, help="captioner only: caption language")
    p.add_argument("--seed", type=int, default=TrainOptions.seed)
    p.add_argument("--epochs", type=int, default=TrainOptions.epochs,
                   help="most epochs (early stopping may end sooner)")
    p.add_argument("--limit", type=int, help="use only the first N episodes of each split (quick runs)")
    p.set_defaults(func=_train)
    p = sub.add_parser("evaluate", help="decode a split and score it")
    p.add_argument("--run", required=True, help="captioner run folder")
    p.add_argument("--split", default="test", choices=("val", "test"))
    p.add_argument("--beam", type=int, default=1, help="beam size (1: greedy)")
    p.add_argument("--lam", type=float, help="kNN mixing weight lambda (default: the run's; 0 turns kNN off)")
    p.add_argument("--temperature", type=float, help="kNN softmax temperature (default: the run's)")
    p.add_argument("--k", type=int, help="kNN neighbours (default: the run's)")
    p.add_argument("--data", help="dataset folder (default: the one the run was trained on)")
    p.set_defaults(func=_evaluate)
    p = sub.add_parser("table", help="the paper's Table 1: 5 methods x seeds, chosen on val, tested on test")
    p.add_argument("--data", required=True, help="dataset folder")
    p.add_argument("--cam", required=True, help="the trained CAM run folder")
    p.add_argument("--runs", default="runs", help="folder of the captioner runs (METHOD-seedS; reused if done)")
    p.add_argument("--out", default="results", help="folder for table1.md/json, sweep.json, figures")
    p.add_argument("--seeds", type=int, nargs="+", default=list(TableSpec.seeds))
    p.add_argument("--epochs", type=int, default=TableSpec.epochs)
    p.add_argument("--jobs", type=int, default=TableSpec.jobs, help="runs trained at once, one thread each")
    p.set_defaults(func=_table)
    p = sub.add_parser("caption", help="caption one stored episode: sentence, p(collision), attention overlay")
    p.add_argument("--run", required=True, help="captioner run folder")
    p.add_argument("--episode", required=True, help="DIR:K, episode K of the dataset in DIR")
    p.add_argument("--out", help="PNG of the attention overlay with the sentence")
    p.set_defaults(func=_caption)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args) or 0
    except BilaError as error:
        print(f"bila-model: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("bila-model: interrupted; re-run the same command to resume from the last epoch", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

