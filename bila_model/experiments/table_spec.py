"""What the paper's Table 1 on our data trains and tests: the kinds of runs, the rows, and the spec.

Every seed trains its own CAM, so that the spread over seeds includes the CAM's. The runs are
``runs/NAME-seedS`` (`KINDS`):

* ``cam`` (supervised: its map and obstacle heads learn what the simulator says is touched) and
  ``cam-paper`` (PonNet's unsupervised attention branch, the paper's);
* the captioners ``nnfcm``, ``rfcm`` and ``sat`` on the seed's ``cam``, ``nnfcm-no-cam`` on no CAM at all
  (the images themselves) and ``nnfcm-paper`` on the seed's ``cam-paper``. ``nnfcm-no-nncm`` trains
  exactly what ``nnfcm`` trains (only its decoding differs), so it is NNFCM's weights decoded with
  lambda = 0: the ablation isolates the NNCM;
* on the first ``generalisation_seeds`` seeds (one by default; none with 0): ``nnfcm-unseen_room`` and
  ``nnfcm-unseen_objects``, each on a CAM of its own CAM split (``cam-unseen_room``, ``cam-unseen_objects``:
  their test episodes, the held-out room and obstacle types, are no CAM's training images), and
  ``nnfcm-caption_mixed`` on the seed's ``cam``, tested where safe episodes make "is anything hit?" a
  question (`grounded_collision`). They are not compared with other rows, and each seed of them trains
  two more CAMs: on one 2-core machine five seeds of them would add about 4 hours to the table's 10.

The stages that train, sweep, test and aggregate them are `bila_model.experiments.table`'s.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

from bila_model.metrics import HEADLINE_METRICS
from bila_model.models import CamConfig
from bila_model.runs import finished_run
from bila_model.train import TrainOptions
from bila_sim import ConfigError, DatasetDir
from bila_sim.data import PARTS

LANG = "en"
"""The language every captioner of the table is trained, decoded and scored in."""
METRICS = HEADLINE_METRICS
TESTED = ("CIDEr-D", "grounded_obstacle_f1")
"""The metrics the full model is tested on against every other main row (the obstacle F1: the issue's headline)."""


@dataclass(frozen=True)
class CamKind:
    """CAM runs ``runs/{name}-seed{s}``, one per seed."""

    name: str
    mode: str  # `CamConfig.mode`
    split: str  # the CAM split trained on (`bila_model.train.CAM_SPLITS`)


@dataclass(frozen=True)
class CaptionerKind:
    """Captioner runs ``runs/{name}-seed{s}``, each on the same seed's run of CAM kind ``cam`` (None: no CAM)."""

    name: str
    method: str
    pipeline: str  # the captioning split trained and tested on (`bila_sim.data.PIPELINES`)
    cam: str | None


Kind = CamKind | CaptionerKind

MAIN_KINDS: tuple[Kind, ...] = (
    CamKind("cam", "supervised", "cam"),
    CaptionerKind("nnfcm", "nnfcm", "caption", "cam"),
    CaptionerKind("nnfcm-no-cam", "nnfcm-no-cam", "caption", None),
    CaptionerKind("rfcm", "rfcm", "caption", "cam"),
    CaptionerKind("sat", "sat", "caption", "cam"),
    CamKind("cam-paper", "paper", "cam"),
    CaptionerKind("nnfcm-paper", "nnfcm", "caption", "cam-paper"),
)
"""A seed's runs of the main table, in the order they are trained (its CAM first)."""
GENERALISATION_KINDS: tuple[Kind, ...] = (
    CamKind("cam-unseen_room", "supervised", "cam_unseen_room"),
    CaptionerKind("nnfcm-unseen_room", "nnfcm", "unseen_room", "cam-unseen_room"),
    CamKind("cam-unseen_objects", "supervised", "cam_unseen_objects"),
    CaptionerKind("nnfcm-unseen_objects", "nnfcm", "unseen_objects", "cam-unseen_objects"),
    CaptionerKind("nnfcm-caption_mixed", "nnfcm", "caption_mixed", "cam"),
)
"""A seed's runs of the generalisation and collision rows (on ``TableSpec.generalisation_seeds`` seeds)."""
KINDS = {kind.name: kind for kind in (*MAIN_KINDS, *GENERALISATION_KINDS)}


@dataclass(frozen=True)
class Row:
    """A row of the table: the runs of captioner kind ``trained``, decoded as ``method`` decodes (the NNCM
    mixes in the datastore for `KNN_METHODS` only), on their pipeline's test split."""

    name: str  # its key in table1.json; each run's test metrics are in metrics-test-table-{name}.json
    label: str
    method: str
    trained: str

    @property
    def pipeline(self) -> str:
        return KINDS[self.trained].pipeline


METHOD_ROWS = (
    Row("nnfcm", "NNFCM (full)", "nnfcm", "nnfcm"),
    Row("nnfcm-no-nncm", "NNFCM w/o NNCM", "nnfcm-no-nncm", "nnfcm"),
    Row("nnfcm-no-cam", "NNFCM w/o CAM", "nnfcm-no-cam", "nnfcm-no-cam"),
    Row("rfcm", "RFCM", "rfcm", "rfcm"),
    Row("sat", "SAT", "sat", "sat"),
)
"""The paper's five methods (the figures show these: the CAM drawn is the seed's supervised one)."""
FULL = METHOD_ROWS[0]
MAIN_ROWS = (*METHOD_ROWS, Row("nnfcm-paper", "NNFCM (paper CAM)", "nnfcm", "nnfcm-paper"))
"""The rows of the main table: each is swept on validation and tested against the full model."""
GENERALISATION_ROWS = (
    Row("nnfcm-unseen_room", "NNFCM, unseen room", "nnfcm", "nnfcm-unseen_room"),
    Row("nnfcm-unseen_objects", "NNFCM, unseen obstacle types", "nnfcm", "nnfcm-unseen_objects"),
    Row("nnfcm-caption_mixed", "NNFCM, with safe episodes", "nnfcm", "nnfcm-caption_mixed"),
)
COLLISION_ROW = GENERALISATION_ROWS[-1]
REFERENCES = {"oracle": "grammar oracle", "geometric": "geometric rule", "template": "fixed template",
              "majority": "majority consequence", "blind": "blind caption"}
"""The base-rate rows shown beside the models (`bila_model.experiments.base_rates.ROWS`), with their labels."""


@dataclass(frozen=True)
class TableSpec:
    """What `bila_model.experiments.table.make_table` computes and where (the ``bila-model table`` options)."""

    data: str  # dataset folder
    runs: str  # folder of the runs, NAME-seedS (reused when finished)
    out: str  # folder for table1.md / table1.json, the sweep, the base rates, the diagnosis and the figures
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)  # one run of every kind per seed
    epochs: int = TrainOptions.epochs  # most epochs per run
    jobs: int = 2  # runs trained at once, one thread each
    ray: str | None = None
    """Run the training and test-decoding jobs as Ray tasks: ``"local"`` on a new local instance of
    ``jobs`` CPUs, else on the cluster at this address (``host:port``, ``auto``, ``ray://host:10001``)."""
    generalisation_seeds: int = 1  # the unseen-room, unseen-objects and collision rows on this many first seeds

    def __post_init__(self) -> None:
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise ConfigError(f"--seeds must be distinct, got {self.seeds}")
        if self.jobs < 1 or self.epochs < 1:
            raise ConfigError("--jobs and --epochs must be positive")
        if not 0 <= self.generalisation_seeds <= len(self.seeds):
            raise ConfigError(f"--generalisation-seeds must be between 0 and the {len(self.seeds)} seeds, "
                              f"got {self.generalisation_seeds}")

    @property
    def generalisation(self) -> bool:
        """Whether the table has the generalisation and collision rows."""
        return self.generalisation_seeds > 0

    def seeds_for(self, item: Kind | Row) -> tuple[int, ...]:
        """The seeds a kind of run is trained on, or a row tested on: all of them for the main table, the
        first `generalisation_seeds` for the generalisation and collision rows."""
        general = item in GENERALISATION_KINDS or item in GENERALISATION_ROWS
        return self.seeds[:self.generalisation_seeds] if general else self.seeds

    def run(self, kind: str, seed: int) -> Path:
        """The run folder of kind ``kind`` (a `KINDS` name) and ``seed``."""
        return Path(self.runs) / f"{kind}-seed{seed}"

    @property
    def kinds(self) -> tuple[Kind, ...]:
        return (*MAIN_KINDS, *GENERALISATION_KINDS) if self.generalisation else MAIN_KINDS

    @property
    def rows(self) -> tuple[Row, ...]:
        return (*MAIN_ROWS, *GENERALISATION_ROWS) if self.generalisation else MAIN_ROWS


def _split_of(kind: Kind) -> str:
    return kind.split if isinstance(kind, CamKind) else kind.pipeline


def check_splits(spec: TableSpec) -> None:
    """Refuse, before any training, a dataset with an empty part in a split the table trains or tests
    on (a small dataset may hold no episode of the held-out room or obstacle types)."""
    splits = DatasetDir(spec.data).splits()
    empty = [f"{s}/{p}" for s in sorted({_split_of(k) for k in spec.kinds}) for p in PARTS if not splits[s][p]]
    if not empty:
        return
    main = {_split_of(k) for k in MAIN_KINDS}
    hint = " or leave out the generalisation rows (--generalisation-seeds 0)" if all(
        e.split("/")[0] not in main for e in empty) else ""
    raise ConfigError(f"{spec.data} has no episodes in {', '.join(empty)}: make a bigger dataset{hint}")


def train_options(spec: TableSpec, seed: int) -> TrainOptions:
    """How every run of the table is trained: its epochs, and the seed of its row."""
    return TrainOptions(epochs=spec.epochs, seed=seed)


def made_with(spec: TableSpec, kind: Kind, seed: int) -> dict:
    """The entries of a run's ``config.json`` that the table decides."""
    common = {"data": str(Path(spec.data).resolve()), "train": asdict(train_options(spec, seed))}
    if isinstance(kind, CamKind):
        return {**common, "kind": "cam", "split": kind.split, "cam": CamConfig(mode=kind.mode).to_dict()}
    cam = None if kind.cam is None else str(spec.run(kind.cam, seed).resolve())
    return {**common, "kind": "captioner", "method": kind.method, "pipeline": kind.pipeline, "cam_run": cam,
            "lang": LANG}


def finished(spec: TableSpec, kind: Kind, seed: int) -> dict | None:
    """The summary of a finished run (`bila_model.runs.finished_run`; a CAM once its test metrics are
    written), None while it is to be trained. A finished run made otherwise (another CAM, dataset or
    epochs, e.g. by an older table) is refused rather than reported as this table's."""
    run = spec.run(kind.name, seed)
    summary = finished_run(run, kind.method if isinstance(kind, CaptionerKind) else "cam")  # a CAM has no datastore
    if summary is None or (isinstance(kind, CamKind) and not (run / "metrics.json").exists()):
        return None
    config = json.loads((run / "config.json").read_text(encoding="utf-8"))
    wrong = [k for k, v in made_with(spec, kind, seed).items() if config.get(k) != v]
    if wrong:
        raise ConfigError(f"{run} was made with other settings ({', '.join(wrong)} in its config.json) than this "
                          "table's: move it away (or pass another --runs) and re-run")
    return summary

