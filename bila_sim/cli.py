"""The ``bila-sim`` command line.

Every failure the user can fix (a bad name, an impossible request, a missing
folder) prints one line to stderr and exits with status 2.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from typing import TYPE_CHECKING

from bila_sim.errors import BilaError, ConfigError
from bila_sim.version import __version__

if TYPE_CHECKING:
    from bila_sim.data.independent import Report as IndependentReport


def _catalog(args: argparse.Namespace) -> None:
    from bila_sim.language import display_name
    from bila_sim.world.catalog import catalog_dict

    data = {kind: [{"name": e["name"], "name_ja": display_name(e["name"], "ja"), **e} for e in entries]
            for kind, entries in catalog_dict().items()}
    if args.json:
        print(json.dumps(data, ensure_ascii=False, indent=1))
        return
    for kind, entries in data.items():
        print(f"{kind} ({len(entries)}):")
        for e in entries:
            print(f"  {e['name']:<24} {e['name_ja']}")


def _preview(args: argparse.Namespace) -> None:
    from bila_sim.viz.preview import contact_sheet, write_png

    sheet = contact_sheet(args.seed, args.size)
    write_png(args.out, sheet)
    print(f"wrote {args.out} ({sheet.shape[1]}x{sheet.shape[0]} px, seed {args.seed})")


def _assets(args: argparse.Namespace) -> None:
    from pathlib import Path

    from bila_sim.world.assets import ASSET_DIR
    from bila_sim.world.bake import bake

    out = Path(args.out) if args.out else ASSET_DIR
    if not out.parent.is_dir():
        raise BilaError(f"cannot bake into {out}: folder {out.parent} does not exist; create it first")
    count, files, size = bake(out)
    print(f"baked {count} objects into {out}: {files} files, {size / 1e6:.2f} MB")


def _generate(args: argparse.Namespace) -> None:
    from bila_sim.config import load_config, with_attention
    from bila_sim.data.generate import generate

    config = load_config(args.config)
    if args.attention:
        config = with_attention(config, args.attention, args.cam_run)
    part = None
    if args.part:
        try:
            i, n = (int(x) for x in args.part.split("/"))
        except ValueError:
            raise ConfigError(f"--part {args.part!r}: write it as I/N, e.g. 0/4") from None
        part = (i, n)
    summary = generate(args.out, args.episodes, args.workers, args.seed, config, part=part, ray_address=args.ray)
    print("\n".join(summary.lines()))
    if part is not None and summary.missing:
        print(f"part {part[0]}/{part[1]} done; {len(summary.missing)} shard(s) of the dataset are not in {args.out} "
              f"yet (e.g. {summary.missing[0]}): the part that finishes last there writes the manifest and splits "
              "(parts made on other disks: copy their shards here and run the same command again)")
    elif part is not None:
        print(f"part {part[0]}/{part[1]} done; every shard of the dataset is present: wrote the manifest and splits")


def _futures(args: argparse.Namespace) -> None:
    from bila_sim.data.futures import futures

    summary = futures(args.dir, args.rollouts, args.split or (), args.workers, ray_address=args.ray)
    print("\n".join(summary.lines()))


def _foresee(args: argparse.Namespace) -> None:
    if (args.episode is None) == (args.pairs is None):
        raise ConfigError("foresee needs --episode K (simulate its candidate placements) or --pairs NAME[/PART] "
                          "(write that split's minimal pairs), not both")
    if args.pairs is not None:
        from bila_sim.data.minimal_pairs import write_pairs

        if args.out or args.candidates is not None or args.rollouts is not None:
            raise ConfigError("--pairs writes DIR/futures/minimal-pairs-NAME-PART.json from the stored futures: "
                              "it takes no --out, --candidates or --rollouts")
        print("\n".join(write_pairs(args.dir, args.pairs).lines()))
        return
    from bila_sim.data.foresee import check_out, foresee, write_foresight

    if args.out:
        check_out(args.out)
    result = foresee(args.dir, args.episode, args.candidates, args.rollouts)
    print("\n".join(result.lines()))
    if args.out:
        write_foresight(result, args.out)
        print(f"wrote {args.out}")


def _validate(args: argparse.Namespace) -> int:
    from bila_sim.data.validate import validate

    print("\n".join(validate(args.dir)))
    if not args.independent:
        return 0
    from bila_sim.data.independent_hedges import independent_check

    report = independent_check(args.dir)
    print("\n".join(_independent_lines(report)))
    return 0 if report.passed else 1


def _independent_lines(report: IndependentReport) -> list[str]:
    """`validate --independent`'s summary: claims by fact kind and verdict, unstated major outcomes,
    and a few examples of each false and doubtful finding."""
    columns = ("claims", "true", "doubtful", "false", "unchecked")
    rows = [f"{kind:<10}" + "".join(f"{getattr(t, c):>10}" for c in columns)
            for kind, t in sorted(report.tallies.items())]
    examples = [f"  {f.verdict} {f.fact}: episode {f.episode} [{f.lang}] {f.measured}"
                + (f": {f.text!r}" if f.text else "")
                for f in sorted(report.findings, key=lambda f: (f.verdict, f.fact.partition("(")[0], f.episode))]
    return [f"independent check: {report.episodes} episodes, {report.captions} captions: "
            + ("passed" if report.passed else "FAILED (a false claim or an unstated major outcome)"),
            f"{'kind':<10}" + "".join(f"{c:>10}" for c in columns), *rows,
            f"major outcomes (once per caption language): {report.majors}, stated by no caption: {report.unstated}",
            *examples]


def _show(args: argparse.Namespace) -> None:
    from bila_sim.data import DatasetDir, replay_frames

    if not (args.out or args.video or args.rerun):
        raise ConfigError("show needs --out F.png (the sheet), --video F.webm (the clip), --rerun F.rrd (a Rerun "
                          "recording), or several of them")
    if args.rerun:
        from bila_sim.report.rerun import check_recording_path, require_rerun

        check_recording_path(args.rerun)  # before anything is simulated
        require_rerun()
    if args.out:
        from bila_sim.report.sheet import episode_sheet

        episode = DatasetDir(args.dir).record(args.episode)
        report, frames = replay_frames(args.dir, args.episode, (episode.first_hit_step, episode.steps - 1))
        episode_sheet(episode, frames, report.agrees, args.out)
        print(f"wrote {args.out} (episode {args.episode})")
    if args.video:
        from bila_sim.report.clips import episode_clip, recorded_clip

        if args.rerun:  # one replay for both
            info, recording = recorded_clip(args.dir, args.episode, args.video, args.rerun)
            agrees = recording.agrees
        else:
            info, report = episode_clip(args.dir, args.episode, args.video)
            agrees = report.agrees
        print(f"wrote {args.video} (episode {args.episode}: {info.frames} frames, {info.seconds:.1f} s at half "
              f"speed, {info.codec}, {info.bytes / 1e3:.0f} kB; replay {'agrees' if agrees else 'DIFFERS'})")
        if args.rerun:
            print(recording.line())
    elif args.rerun:
        from bila_sim.report.rerun import episode_recording

        print(episode_recording(args.dir, args.episode, args.rerun).line())


def _replay(args: argparse.Namespace) -> int:
    from bila_sim.data.replay import replay

    report = replay(args.dir, args.episode, rollout=args.rollout)
    print("\n".join(report.lines()))
    return 0 if report.agrees else 1


def _card(args: argparse.Namespace) -> None:
    from bila_sim.report.card import write_card

    write_card(args.dir, args.out, args.base_rates)
    print(f"wrote {args.out}")


def _browse(args: argparse.Namespace) -> None:
    from bila_sim.report.browse import browse

    summary = browse(args.dir, args.out, args.run or (), args.split, args.limit, not args.no_clips, args.workers,
                     foresee_candidates=args.foresee, foresee_rollouts=args.foresee_rollouts)
    print("\n".join(summary.lines()))


def _export(args: argparse.Namespace) -> None:
    from bila_sim.data.export import export

    report = export(args.dir, args.out, args.format, args.split, workers=args.workers, limit=args.limit,
                    target_camera=args.target_camera)
    print("\n".join(report.lines()))


def build_parser() -> argparse.ArgumentParser:
    from bila_sim.episode.policy import attention_providers

    parser = argparse.ArgumentParser(prog="bila-sim", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"bila-sim {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("catalog", help="list the rooms, destinations, obstacles and targets")
    p.add_argument("--json", action="store_true", help="print the whole catalogue as JSON")
    p.set_defaults(func=_catalog)
    p = sub.add_parser("preview", help="write a contact sheet of the six destination types")
    p.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    p.add_argument("--out", required=True, help="PNG file to write")
    p.add_argument("--size", type=int, default=224, help="image edge in pixels (default 224)")
    p.set_defaults(func=_preview)
    p = sub.add_parser("generate", help="generate a dataset of episodes (parallel, resumable)")
    p.add_argument("--out", required=True, help="dataset folder (created; re-run the same command to resume)")
    p.add_argument("--episodes", type=int, required=True, help="number of episode attempts")
    p.add_argument("--workers", type=int, help=f"worker processes (default: the cores, {os.cpu_count()} here; with "
                   "--ray: one per CPU of the cluster, and the CPUs of a local Ray instance)")
    p.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    p.add_argument("--config", help="JSON configuration file (see bila_sim/config.py), or a packaged preset's name, "
                   "e.g. `default`, the preset `make dataset` makes; without it, the built-in defaults")
    p.add_argument("--attention", choices=list(attention_providers()),
                   help="attention provider of the placement policy (overrides the configuration)")
    p.add_argument("--cam-run", help="with --attention cam: the trained CAM run folder")
    p.add_argument("--part", help="I/N: make only shards s with s %% N == I (one machine or scheduler task of N, "
                   "e.g. a SLURM array on shared storage); the part that finds every shard present writes the index")
    p.add_argument("--ray", nargs="?", const="local", metavar="ADDRESS",
                   help="make the shards on Ray actors, one per CPU: with no ADDRESS on a new local Ray instance, "
                   "else on that cluster (host:port, auto, ray://host:10001); needs bila[ray]")
    p.set_defaults(func=_generate)
    p = sub.add_parser("futures", help="simulate each episode's rollouts under the execution noise (resumable)")
    p.add_argument("dir", help="dataset folder")
    p.add_argument("--rollouts", type=int, help="noisy rollouts per episode asked for (default: the configuration's "
                   "futures counts; an episode keeps any more it has)")
    p.add_argument("--split", action="append", metavar="NAME[/PART]",
                   help="only the episodes of this split or part, e.g. cam/test (repeatable; default: all)")
    p.add_argument("--workers", type=int, help=f"worker processes (default: the cores, {os.cpu_count()} here; with "
                   "--ray: one per CPU of the cluster)")
    p.add_argument("--ray", nargs="?", const="local", metavar="ADDRESS",
                   help="simulate on Ray actors (which must see the dataset folder): no ADDRESS starts a local Ray "
                   "instance, else that cluster; needs bila[ray]")
    p.set_defaults(func=_futures)
    p = sub.add_parser("foresee", help="simulate an episode's candidate placements under the execution noise "
                       "(risk of each, the safest), or write a split's minimal pairs")
    p.add_argument("dir", help="dataset folder")
    p.add_argument("--episode", type=int, help="episode index: rebuild its scene and simulate candidate placements")
    p.add_argument("--candidates", type=int, help="candidate placements drawn by the policy (default 16)")
    p.add_argument("--rollouts", type=int, help="noisy rollouts per candidate (default: the dataset's "
                   "futures.rollouts)")
    p.add_argument("--out", metavar="FILE.json", help="also write the candidates and their risks as JSON")
    p.add_argument("--pairs", metavar="NAME[/PART]", help="instead: write the minimal pairs of this split part "
                   "(default part test) from its futures into DIR/futures/minimal-pairs-NAME-PART.json")
    p.set_defaults(func=_foresee)
    p = sub.add_parser("validate", help="check a dataset's schema, checksums, counts, splits and futures")
    p.add_argument("dir", help="dataset folder")
    p.add_argument("--independent", action="store_true", help="also check every caption's facts against the "
                   "episode measured anew (docs/truth.md); exit status 1 if one is false or a major outcome unstated")
    p.set_defaults(func=_validate)
    p = sub.add_parser("show", help="write a picture, a clip or a Rerun recording of one episode")
    p.add_argument("dir", help="dataset folder")
    p.add_argument("--episode", type=int, required=True, help="episode index")
    p.add_argument("--out", help="PNG file to write (the sheet)")
    p.add_argument("--video", help="video file to write: the placement re-simulated, .webm (VP9) or .mp4 (H.264)")
    p.add_argument("--rerun", metavar="F.rrd", help="Rerun recording to write: the placement re-simulated in 3D on a "
                   "timeline, with the contacts, outcomes and head camera (docs/rerun.md; needs bila[rerun])")
    p.set_defaults(func=_show)
    p = sub.add_parser("replay", help="re-simulate one episode and compare its events with the stored ones")
    p.add_argument("dir", help="dataset folder")
    p.add_argument("--episode", type=int, required=True, help="episode index")
    p.add_argument("--rollout", type=int, help="replay this rollout of the episode's futures instead (0: the nominal "
                   "plan) and compare its outcomes with the stored ones")
    p.set_defaults(func=_replay)
    p = sub.add_parser("card", help="write the dataset card (Markdown) of a dataset")
    p.add_argument("dir", help="dataset folder")
    p.add_argument("--out", required=True, help="Markdown file to write, e.g. data_cards/NAME.md")
    p.add_argument("--base-rates", metavar="FILE.json", help="the base-rates-caption-test.json that `bila-model "
                   "base-rates --data DIR` wrote for this dataset: the baselines' scores (default: none shown)")
    p.set_defaults(func=_card)
    p = sub.add_parser("browse", help="write a static site of a dataset and of captioner runs' outputs")
    p.add_argument("dir", help="dataset folder")
    p.add_argument("--out", required=True, help="folder of the site (created; clips in it are reused)")
    p.add_argument("--run", action="extend", nargs="+", metavar="RUN",
                   help="captioner run folders, evaluated (one or more; repeatable)")
    p.add_argument("--split", help="only the episodes of this split (NAME or NAME/PART, e.g. caption/test)")
    p.add_argument("--limit", type=int, help="only the first N episodes")
    p.add_argument("--no-clips", action="store_true", help="write no clips (no re-simulation)")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="processes rendering clips "
                   "(default: cores)")
    p.add_argument("--foresee", type=int, metavar="M", help="also simulate M candidate placements of every episode "
                   "and show them as a risk map (bila-sim foresee: (M + 1) x R rollouts per page)")
    p.add_argument("--foresee-rollouts", type=int, metavar="R", help="with --foresee: noisy rollouts per candidate "
                   "(default: the dataset's futures.rollouts)")
    p.set_defaults(func=_browse)
    p = sub.add_parser("export", help="write a dataset in another tool's format (hf: a Hugging Face parquet folder; "
                       "lerobot: a LeRobotDataset v3.0 folder of the placements re-simulated)")
    p.add_argument("dir", help="dataset folder")
    p.add_argument("--format", required=True, help="hf (Hugging Face datasets: parquet, images as Image features) "
                   "or lerobot (LeRobotDataset v3.0: 25 fps of hand state, action and H.264 video per episode)")
    p.add_argument("--out", required=True, help="folder to write (must not exist yet)")
    p.add_argument("--split", action="append", help="only this split of splits.json (hf: repeatable, default all; "
                   "lerobot: one split, default cam, which holds every episode)")
    p.add_argument("--limit", type=int, metavar="N", help="lerobot: only the first N episodes of each part")
    p.add_argument("--workers", type=int, help=f"lerobot: processes re-simulating episodes (default: the cores, "
                   f"{os.cpu_count()} here)")
    p.add_argument("--target-camera", action="store_true", help="lerobot: also the hand's close-up camera "
                   "(observation.images.target; about doubles the time)")
    p.set_defaults(func=_export)
    p = sub.add_parser("assets", help="re-bake the object meshes and manifest (byte-for-byte reproducible)")
    p.add_argument("--out", help="folder to bake into (default: the package's bila_sim/assets/)")
    p.set_defaults(func=_assets)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args) or 0
    except BilaError as error:
        print(f"bila-sim: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("bila-sim: interrupted; re-run the same command to continue", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
