"""``dsm compare``: variants replayed on one tracking pass (shared boxes), agreement with the
reference, FPGA estimates for fixed-point variants, the CLI."""

from __future__ import annotations

import json

import pytest

from hwcodesign.cli import main
from hwcodesign.dsm.compare import compare, load_clips, parse_variant
from hwcodesign.dsm.synth import SynthOptions, load_base_faces, synthesize
from hwcodesign.errors import ConfigError, DatasetError


@pytest.fixture(scope="module")
def synth_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth")
    faces = load_base_faces(split="dev")[1:2]
    synthesize(faces, out, SynthOptions(duration_s=3.0, fps=10.0, width=320, height=240,
                                        eye_px=50.0), seed=2)
    return out


@pytest.fixture(scope="module")
def small_dat(tmp_path_factory):
    from hwcodesign.ert import load_dat, save_dat
    from hwcodesign.resources import resolve_model

    path = tmp_path_factory.mktemp("model") / "small.dat"
    save_dat(load_dat(resolve_model("dlib-68")).cut(3, 10), path)
    return path


def test_variants_share_boxes_and_reference_agrees_with_itself(synth_dir, small_dat, tmp_path):
    variants = [parse_variant("ref=dlib-68"), parse_variant("same=dlib-68:float"),
                parse_variant(f"small={small_dat}:fixed")]
    results = compare(load_clips(synth_dir), variants, out_dir=tmp_path)
    rows = {r.name: r.row() for r in results}
    assert rows["same"]["closed_agree_pct"] == 100.0 and rows["same"]["flipped_events"] == 0
    assert rows["same"]["ear_rmse_vs_ref"] == 0.0
    assert rows["ref"]["blinks_true"] >= 0 and rows["ref"]["blink_f1_overlap"] is not None
    assert rows["ref"]["fpga_estimates"] is None
    est = rows["small"]["fpga_estimates"]
    assert set(est) == {"zcu102", "zcu104", "kv260"} and est["zcu102"]["ms_per_face"] > 0
    clip = next(p for p in tmp_path.iterdir() if p.is_dir())
    boxes = {}
    for name in ("ref", "same", "small"):
        recs = [json.loads(line) for line in (clip / f"{name}.jsonl").read_text().splitlines()]
        boxes[name] = [r["box"] for r in recs if r["type"] == "frame"]
    assert boxes["ref"] == boxes["same"] == boxes["small"]  # one tracking pass for all
    assert sum(b is not None for b in boxes["ref"]) >= 25


def test_parse_variant_errors(tmp_path):
    with pytest.raises(ConfigError, match="NAME=MODEL"):
        parse_variant("dlib-68")
    with pytest.raises(ConfigError, match="backend must be one of"):
        parse_variant("a=dlib-68:gpu")
    with pytest.raises(ConfigError, match="too many"):
        parse_variant("a=dlib-68:fixed:q.yaml:x")
    with pytest.raises(DatasetError, match="no clips.json"):
        load_clips(tmp_path)
    with pytest.raises(ConfigError, match="--truth goes with a single video"):
        load_clips(tmp_path, truth=tmp_path / "t.tag")
    with pytest.raises(ConfigError, match="must differ"):
        compare([], [parse_variant("a=dlib-68"), parse_variant("a=dlib-68")])


def test_compare_cli(synth_dir, tmp_path, capsys):
    out = tmp_path / "rows.json"
    assert main(["dsm", "compare", str(synth_dir), "--variant", "float=dlib-68",
                 "--max-frames", "12", "--relative-threshold", "0.7", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "| float | float |" in text and "estimates" in text
    assert json.loads(out.read_text())[0]["variant"] == "float"
    video = next(synth_dir.glob("*.mp4"))
    assert main(["dsm", "compare", str(video), "--truth", str(video.with_suffix(".tag")),
                 "--variant", "float=dlib-68", "--max-frames", "10", "--json", str(out)]) == 0
    assert json.loads(out.read_text())[0]["eval"]["duration_s"] == 3.0  # the truth's length
    capsys.readouterr()
    assert main(["dsm", "compare", str(synth_dir), "--variant", "x"]) == 2
    assert "NAME=MODEL" in capsys.readouterr().err
    assert main(["dsm", "compare", str(tmp_path / "none.mp4"), "--variant", "a=dlib-68"]) == 2
    assert "video not found" in capsys.readouterr().err
    assert main(["dsm", "compare", str(synth_dir), "--variant", "a=dlib-68",
                 "--relative-threshold", "2"]) == 2
    assert "--relative-threshold must be in (0, 1)" in capsys.readouterr().err
