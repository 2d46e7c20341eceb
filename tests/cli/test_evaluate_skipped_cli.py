"""``evaluate`` keeps the pairs OCID's enumeration skips for a grasp-less instance as COCO misses
(GSMR-CNN's evaluation, the default) or drops them (``--skipped-pairs drop``)."""

from __future__ import annotations

import json
import shutil

from typer.testing import CliRunner

from sgcli.cli import app
from sgcli.datasets.episodes import skipped_pairs
from sgcli.datasets.index import build_index
from sgcli.datasets.ocid import OcidDataset
from tests.datasets import ocid_fixture as fx

runner = CliRunner()
GRASPLESS = 20  # a GSMR test class with one instance in the validation frame


def invoke(*args):
    return runner.invoke(app, ["--quiet", *[str(a) for a in args]])


def test_skipped_pairs_are_coco_misses_by_default(tmp_path):
    root = tmp_path / "ocid"
    info = fx.build_ocid_fixture(root)
    (key,) = info["validation"]
    seq, name = fx.VALIDATION[0]
    stem = name.removesuffix(".png")
    reader = OcidDataset(root)
    index = build_index(reader, reader.frame_refs("object"), None)
    protocol = reader.episode_protocol("object")
    assert skipped_pairs(index, reader.split_spec("object").classes, protocol) == []  # as built
    shutil.rmtree(root / seq / "Annotations_per_class" / stem / str(GRASPLESS))  # its only instance: no grasp
    cache = tmp_path / "cache"

    reader = OcidDataset(root)
    index = build_index(reader, reader.frame_refs("object"), None)
    assert skipped_pairs(index, reader.split_spec("object").classes, protocol) == [(key, GRASPLESS)]

    assert invoke("propose", "ocid", "--root", root, "--cache", cache).exit_code == 0
    base = ["--root", root, "--cache", cache, "--split", "object"]
    result = invoke("score", "ocid", *base)
    assert result.exit_code == 0, result.output
    results = cache / "ocid" / "classic+handcrafted" / "results"
    numbers, gts = {}, {}
    for mode in ("miss", "drop"):
        args = [] if mode == "miss" else ["--skipped-pairs", "drop"]
        result = invoke("evaluate", "ocid", *base, *args)
        assert result.exit_code == 0, result.output
        suffix = "" if mode == "miss" else "+skipped-drop"
        summary = json.loads((results / f"results-object-same-image-s0{suffix}.json").read_text())
        assert summary["config"]["skipped_pairs"] == mode and summary["config"]["skipped_pair_count"] == 1
        (run,) = summary["runs"]
        assert run["extra"]["skipped_pairs"] == mode and run["extra"]["skipped_pair_count"] == 1
        assert GRASPLESS not in {int(c) for c in run["class_iou"]}  # mIoU: the scored episodes only
        gt = json.loads((results / f"coco-object-1shot-s0-same-image{suffix}" / "coco_gt.json").read_text())
        assert run["extra"]["coco_gt"].endswith(f"coco-object-1shot-s0-same-image{suffix}/coco_gt.json")
        numbers[mode], gts[mode] = run, gt
    miss, drop = gts["miss"], gts["drop"]
    episodes = numbers["drop"]["episodes"]
    assert numbers["miss"]["episodes"] == episodes
    assert len(drop["images"]) == episodes and len(miss["images"]) == episodes + 1
    missed = [a for a in miss["annotations"] if a["category_id"] == GRASPLESS]
    assert len(missed) == 1 and not any(a["category_id"] == GRASPLESS for a in drop["annotations"])
    assert missed[0]["area"] == info["frames"][key]["areas"][fx.LABELS[seq].index(GRASPLESS) + 1]
    # drop gives sgcli's former numbers (3 episodes: AP 0.835, AR1 0.833); miss: AP 0.626, AR1 0.625
    assert numbers["miss"]["ap"] < numbers["drop"]["ap"]
    assert numbers["miss"]["ar1"] < numbers["drop"]["ar1"]
    for metric in ("miou", "fb_iou", "class_iou"):
        assert numbers["miss"][metric] == numbers["drop"][metric]
