"""The data card: every section present, its numbers equal to the data, deterministic, clear errors.

The card is written for the session's tiny real dataset (``tiny_data`` in
tests/conftest.py); the numbers it prints are checked against values recomputed
here from the manifest, shards and splits directly, not through `bila_sim.report.card`. The baselines'
scores come from a ``bila-model base-rates`` file made here by hand (the card only shows them).
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import cv2
import h5py
import pytest

from bila_sim.data.shards import DatasetDir, DatasetError, ShardReader
from bila_sim.errors import BilaError
from bila_sim.facts import OUTCOME_KINDS
from bila_sim.language import display_name, primary_object
from bila_sim.report.card import english_tokenizer, write_card
from bila_sim.world import catalog

SECTIONS = ("## Purpose", "## How it was generated", "## Sizes and splits", "## Distributions", "## Outcomes",
            "## Futures", "## Language", "## Caption baselines", "## Example captions", "## Random captions",
            "## Example pictures", "## Known limitations", "## License", "## Checksum")
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def data_dir(tiny_data: Path) -> Path:
    return tiny_data


@pytest.fixture(scope="module")
def card(data_dir: Path, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("cards")
    write_card(data_dir, out / "tiny.md")
    return out / "tiny.md"


def _captions(data_dir: Path, lang: str) -> list[str]:
    texts = []
    for path in sorted(data_dir.glob("shard-*.h5")):
        with ShardReader(path) as reader:
            for row in range(len(reader)):
                caps = reader.table("captions", row)
                texts += [t for lg, t in zip(caps["lang"], caps["text"], strict=True) if lg == lang]
    return texts


def _language_row(text: str, lang: str) -> list[str]:
    row = next(line for line in text.splitlines() if line.startswith(f"| {lang} |"))
    return [cell.strip() for cell in row.strip("|").split("|")]


def test_card_has_every_section_in_order(card: Path):
    text = card.read_text(encoding="utf-8")
    positions = [text.index(section) for section in SECTIONS]
    assert positions == sorted(positions)
    assert "Nearest Neighbor Future Captioning" in text and "BILA-caption 2.0" in text
    assert "CC BY 4.0" in text and "MIT" in text


def test_card_numbers_match_the_data(data_dir: Path, card: Path):
    text = card.read_text(encoding="utf-8")
    manifest = json.loads((data_dir / "manifest.json").read_text())
    episodes = 0
    for path in sorted(data_dir.glob("shard-*.h5")):
        with ShardReader(path) as reader:
            episodes += len(reader)
    assert f"| episodes written | {episodes} |" in text
    assert "| episode attempts | 24 |" in text  # tiny_data: 24 attempts in shards of 12
    assert f"--episodes 24 --seed {manifest['seed']}" in text
    for name, parts in json.loads((data_dir / "splits.json").read_text()).items():
        counts = " | ".join(str(len(parts[p])) for p in ("train", "val", "test"))
        assert f"| `{name}` | {counts} | {sum(map(len, parts.values()))} |" in text
    assert manifest["splits_sha256"] in text
    with ShardReader(data_dir / "shard-00000.h5") as reader:
        assert json.loads(reader.attrs["provenance"])["git_revision"] in text
    assert "| `dataset.shard_size` | `12` |" in text


def _rollout_facts(rows: list[tuple[str, int, int]]) -> tuple:
    """docs/futures.md's facts of one rollout from its outcome rows (kind, subject, object) in order: whether it
    collides, what is touched, the primary obstacle, the consequences."""
    touched = {o for k, _, o in rows if k in ("hit", "lands_on", "knocks") and o >= 5}
    primary = next((o for test in (lambda k, s: k == "lands_on", lambda k, s: k == "hit" and s == 4,
                                   lambda k, s: k == "hit") for k, s, o in rows if test(k, s)), -1)
    consequences = {(k, s, o if k == "lands_on" else -1) for k, s, o in rows
                    if k in ("tips_over", "falls_off", "rolls", "pushed", "lands_on")}
    return any(k in ("hit", "lands_on") for k, _, _ in rows), touched, primary, consequences


def test_the_futures_section_counts_the_stable_episodes_of_each_part(data_dir: Path, card: Path):
    """Recomputed from the futures files with h5py alone: per episode, every noisy rollout's facts from
    its outcome rows, against rollout 0's."""
    text = card.read_text(encoding="utf-8")
    splits = json.loads((data_dir / "splits.json").read_text())
    stable: dict[int, bool] = {}
    for path in sorted((data_dir / "futures").glob("shard-*.h5")):
        with h5py.File(path, "r") as f:
            ro, oc = f["rollouts/offset"][()], f["outcomes/offset"][()]
            kinds = [k.decode() for k in f["outcomes/kind"][()]]
            subjects, objects, which = f["outcomes/subject"][()], f["outcomes/object"][()], f["outcomes/rollout"][()]
            for row, index in enumerate(f["index"][()].tolist()):
                rows: dict[int, list] = {r: [] for r in range(ro[row + 1] - ro[row])}
                for i in range(oc[row], oc[row + 1]):
                    rows[int(which[i])].append((kinds[i], int(subjects[i]), int(objects[i])))
                if len(rows) > 1:
                    stable[index] = all(_rollout_facts(rows[r]) == _rollout_facts(rows[0]) for r in rows)
    for part in ("val", "test"):
        members = [k for k in splits["cam"][part] if k in stable]
        assert members, part  # cam's val and test parts get the most rollouts
        share = f"{sum(stable[k] for k in members) / len(members):.1%}"
        row = next(line for line in text.splitlines() if line.startswith(f"| cam/{part} |"))
        assert f"| {len(members)} of {len(splits['cam'][part])} |" in row
        assert row.split("|")[-4].strip() == share, row


def test_english_vocabulary_is_recomputed_alike(data_dir: Path, card: Path):
    texts = _captions(data_dir, "en")
    words = [w.strip("'") for t in texts for w in re.split(r"[^a-z']+", t.lower())]
    vocabulary = {w for w in words if w}
    row = _language_row(card.read_text(encoding="utf-8"), "en")
    assert row[1:4] == [str(len(texts)), str(len(set(texts))), str(len(vocabulary))]


def test_english_tokens_keep_inner_apostrophes_and_drop_digits():
    assert english_tokenizer().split("The Rubik's cube, 2 apples.") == ["the", "rubik's", "cube", "apples"]


def test_japanese_vocabulary_uses_sudachi_mode_c(data_dir: Path, card: Path):
    sudachipy = pytest.importorskip("sudachipy")
    tokenizer = sudachipy.Dictionary(dict="core").tokenizer(mode=sudachipy.SplitMode.C)
    texts = _captions(data_dir, "ja")
    vocabulary = {m.surface() for t in texts for m in tokenizer.tokenize(t)
                  if m.part_of_speech()[0] not in ("補助記号", "空白")}
    row = _language_row(card.read_text(encoding="utf-8"), "ja")
    assert row[1] == str(len(texts)) and row[3] == str(len(vocabulary)) and row[4] == "tokens"
    assert "SudachiPy split mode C" in row[-1]


def test_without_a_japanese_tokenizer_the_card_says_so(data_dir: Path, tmp_path: Path):
    """Written by a process in which SudachiPy cannot be imported. A fresh process: bila_sim loads the
    Japanese tokenizer once per process, so hiding the module here would not undo an earlier load."""
    code = "\n".join([
        "import sys",
        "sys.modules['sudachipy'] = None  # makes `import sudachipy` fail",
        "from pathlib import Path",
        "from bila_sim.report.card import write_card",
        f"write_card(Path({str(data_dir)!r}), Path({str(tmp_path / 'plain.md')!r}))",
    ])
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    row = _language_row((tmp_path / "plain.md").read_text(encoding="utf-8"), "ja")
    assert row[4] == "characters" and "not tokenized" in row[-1]


def test_pictures_exist_and_are_small_pngs(card: Path):
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", card.read_text(encoding="utf-8"))
    assert 1 <= len(links) <= 6
    assert all(link.startswith("tiny_files/") for link in links)
    for link in links:
        path = card.parent / link
        assert path.read_bytes()[:8] == PNG
        image = cv2.imread(str(path))
        assert image.shape[1] == 5 * 112 and image.shape[0] < 300
    assert sorted(p.name for p in (card.parent / "tiny_files").iterdir()) == sorted(Path(x).name for x in links)


def test_writing_twice_gives_the_same_bytes(data_dir: Path, card: Path):
    before = {p: p.read_bytes() for p in [card, *sorted((card.parent / "tiny_files").iterdir())]}
    write_card(data_dir, card)
    assert {p: p.read_bytes() for p in before} == before


def test_a_folder_without_manifest_says_to_generate_first(tmp_path: Path):
    with pytest.raises(DatasetError, match="bila-sim generate") as error:
        write_card(tmp_path, tmp_path / "card.md")
    assert "\n" not in str(error.value)
    assert not (tmp_path / "card.md").exists()


def test_an_output_folder_that_does_not_exist_is_refused(data_dir: Path, tmp_path: Path):
    with pytest.raises(BilaError, match="does not exist"):
        write_card(data_dir, tmp_path / "missing" / "card.md")
    assert not (tmp_path / "missing").exists()


def _table_after(text: str, heading: str) -> list[list[str]]:
    """The rows (cells) of the first Markdown table after the line starting with ``heading``."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(heading))
    first = next(i for i in range(start, len(lines)) if lines[i].startswith("|"))
    rows = []
    for line in lines[first + 2:]:
        if not line.startswith("|"):
            break
        rows.append([cell.strip() for cell in line.strip("|").split("|")])
    return rows


def test_outcome_sets_and_shapes_match_the_shards(data_dir: Path, card: Path):
    text = card.read_text(encoding="utf-8")
    data = DatasetDir(data_dir)
    records = [data.record(i) for p in ("train", "val", "test") for i in data.splits()["cam"][p]]
    sets = {}
    for r in records:
        name = ", ".join(f"`{k}`" for k in OUTCOME_KINDS if k in {o.kind for o in r.outcomes}) or "none"
        sets[name] = sets.get(name, 0) + 1
    rows = _table_after(text, "Outcome sets")
    assert {row[0]: int(row[1]) for row in rows} == sets
    assert all(row[2] == f"{int(row[1]) / len(records):.1%}" for row in rows)
    shape = {o.name: o.shape for o in catalog.OBJECTS}
    rows = {row[0]: [int(x) for x in row[1:]] for row in _table_after(text, "Outcomes per shape")}
    assert list(rows)[:len(catalog.SHAPES)] == list(catalog.SHAPES)
    for k, kind in enumerate(OUTCOME_KINDS):
        for name in catalog.SHAPES:
            assert rows[name][k] == sum(o.kind == kind and shape.get(r.names[o.subject]) == name
                                        for r in records for o in r.outcomes), (name, kind)
        assert sum(counts[k] for counts in rows.values()) == sum(o.kind == kind for r in records for o in r.outcomes)


ROWS = ("oracle", "template", "majority", "geometric", "blind")


def _base_rates(data_dir: Path, out: Path, **changes) -> Path:
    """A base-rates file as ``bila-model base-rates --data DATA --pipeline caption --split test`` writes it
    (scores made up: the card shows them, it does not check them), with ``changes`` to its keys."""
    scores = {lang: {row: {"CIDEr-D": 261.96 - 40.04 * i - (lang == "ja"), "BLEU-4": 63.12 - i, "METEOR": 44.45,
                           "ROUGE-L": 76.75, "grounded_obstacle_f1": 100.0} for i, row in enumerate(ROWS)}
              for lang in ("en", "ja")}
    chance = {"collision_brier": 0.0125, "touched_brier": 0.02, "consequence_brier": 0.0625,
              "expected_obstacle_f1": 97.25, "expected_consequence_f1": 71.5}
    for lang in scores:
        scores[lang]["ceiling"] = {**dict.fromkeys(("CIDEr-D", "BLEU-4", "METEOR", "ROUGE-L")), **chance}
    rows = {**{row: {"inputs": f"what {row} reads", "caption": True} for row in ROWS},
            "ceiling": {"inputs": "the other noisy rollouts of the episode (leave one out)", "caption": False}}
    hard = {"size": 3, "collisions": 3, "reasons": {"mode_prior": 0, "overlap": 2, "swept": 1, "uncertain": 0},
            "scores": {lang: {"ceiling": {**chance, "collision_brier": 0.25}} for lang in scores}}
    result = {"data": str(data_dir), "pipeline": "caption", "split": "test", "dataset_sha256":
              DatasetDir(data_dir).content_sha256(), "scores": scores, "rows": rows, "hard": hard,
              "futures": {"episodes": 5, "rollouts": 40, "stable": 2}, **changes}
    out.write_text(json.dumps({k: v for k, v in result.items() if v is not None}), encoding="utf-8")
    return out


def test_without_base_rates_the_card_says_which_command_scores_the_baselines(data_dir: Path, card: Path):
    text = card.read_text(encoding="utf-8")
    section = text[text.index("## Caption baselines"):text.index("## Example captions")]
    assert "No scores on this card" in section and "bila-model base-rates --data" in section
    assert "--base-rates" in section and "| language | baseline" not in section
    test = DatasetDir(data_dir).splits()["caption"]["test"]
    assert f"on the {len(test)} episodes of `caption/test`" in section
    r = DatasetDir(data_dir).record(test[0])
    obstacle = display_name(primary_object(list(r.outcomes), r.names), "en")
    template = f"The {display_name(r.target, 'en')} being placed will hit the {obstacle} and tip over."
    examples = re.findall(r"^- (en|ja) (oracle|template|blind): (.+)$", section, re.MULTILINE)
    assert [(lang, name) for lang, name, _ in examples] == [(lang, name) for lang in ("en", "ja")
                                                            for name in ("oracle", "template", "blind")]
    assert ("en", "template", template) in examples


def test_the_card_shows_the_scores_of_bila_model_base_rates(data_dir: Path, card: Path, tmp_path: Path):
    out = tmp_path / "scored.md"
    write_card(data_dir, out, _base_rates(data_dir, tmp_path / "base-rates-caption-test.json"))
    text = out.read_text(encoding="utf-8")
    rows = {(row[0], row[1]): row[2:] for row in _table_after(text, "| language | baseline")}
    assert list(rows) == [(lang, row) for lang in ("en", "ja") for row in ROWS]
    assert rows["en", "oracle"] == ["262.0", "63.1", "44.5", "76.8", "100.0%"]  # the file's numbers, .1f
    assert rows["ja", "blind"][0] == f"{261.96 - 40.04 * 4 - 1:.1f}"
    assert rows["en", "blind"][-1] == f"{(261.96 - 160.16) / 261.96:.1%}"
    assert "No scores" not in text
    foresight = _table_after(text, "| row | reads")
    assert foresight[-1] == ["ceiling", "the other noisy rollouts of the episode (leave one out)", "0.013", "0.020",
                             "0.062", "97.2", "71.5"]  # the file's numbers (.3f, .1f); a caption-less row: no n-grams
    assert foresight[0][:3] == ["oracle", "what oracle reads", "n/a"]
    assert "The hard split: the 3 test episodes (3 colliding)" in text and "overlap 2, swept 1" in text
    assert _table_after(text[text.index("The hard split"):], "| row | reads")[-1][2] == "0.250"
    plain = card.read_text(encoding="utf-8")  # only the baselines and what is knowable differ without scores
    def cut(t: str) -> str:
        knowable = t.find("\n\nWhat is knowable")
        head = t[:knowable] + "\n\n" if knowable >= 0 else t[:t.index("## Language")]
        return (head + t[t.index("## Language"):t.index("## Caption baselines")]
                + t[t.index("## Example captions"):])

    assert cut(text).replace("scored_files", "tiny_files") == cut(plain)


@pytest.mark.parametrize(("changes", "message"), [
    ({"dataset_sha256": "0" * 64}, "scores another dataset"),
    ({"dataset_sha256": None}, "no dataset_sha256"),
    ({"split": "val"}, "scores caption/val"),
    ({"scores": {"en": {"oracle": {"CIDEr-D": "many"}}}}, "not language -> row -> metric -> number"),
    ({"hard": None}, "no foresight rows"),
])
def test_a_base_rates_file_of_another_dataset_is_refused(data_dir: Path, tmp_path: Path, changes, message):
    rates = _base_rates(data_dir, tmp_path / "rates.json", **changes)
    done = subprocess.run([sys.executable, "-m", "bila_sim.cli", "card", str(data_dir), "--out",
                           str(tmp_path / "card.md"), "--base-rates", str(rates)], capture_output=True, text=True)
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert message in done.stderr and f"bila-model base-rates --data {data_dir}" in done.stderr
    assert not (tmp_path / "card.md").exists()
    with pytest.raises(BilaError, match="does not exist"):
        write_card(data_dir, tmp_path / "card.md", tmp_path / "missing.json")


def test_twenty_random_captions_per_language_from_the_data(data_dir: Path, card: Path):
    text = card.read_text(encoding="utf-8")
    section = text[text.index("## Random captions"):text.index("## Example pictures")]
    for lang in ("en", "ja"):
        block = section[section.index(f"\n{lang}:\n"):]
        shown = re.findall(r"^\d+\. \(episode (\d+)\) (.+)$", block, re.MULTILINE)[:20]
        stored = set(_captions(data_dir, lang))
        assert len(shown) == 20 and all(t in stored for _, t in shown), lang


def test_the_card_counts_no_leak_between_captioner_and_cam(card: Path):
    text = card.read_text(encoding="utf-8")
    rows = _table_after(text, "Each captioning split is nested")
    assert [row[0] for row in rows] == ["`caption`", "`caption_mixed`", "`unseen_room`", "`unseen_objects`"]
    assert all(row[2] == "0" for row in rows) and "Nesting: every part inside its CAM part." in text
