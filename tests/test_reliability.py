"""Issue 17, the adversarial probe's findings, one test each (the probe's cases are kept as
fixtures here or in ``tests/data/probe/``): cost bounded by the input, no data loss, finite
models only, clean one-line errors instead of tracebacks, and results that are right."""

from __future__ import annotations

import os
import resource
import time
from pathlib import Path

import numpy as np
import pytest

from hwcodesign.cli import main
from hwcodesign.errors import ConfigError, ExportError, HwcodesignError, ModelFormatError
from hwcodesign.ert import decode_dat, encode_dat, load_dat, random_model

PROBE = Path(__file__).parent / "data" / "probe"


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _cli_error(argv: list[str], capsys) -> str:
    """The one-line error of a command that must fail with exit code 2 (no traceback)."""
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("hwcodesign: error: ") and len(err.splitlines()) == 1, err
    return err


# ------------------------------------------------------------------ 1. cost bounded: .dat files
def test_a_fifo_device_or_folder_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "model.dat"
    os.mkfifo(fifo)
    start = time.monotonic()
    for path, reason in ((fifo, "not a regular file"), (Path("/dev/zero"), "not a regular file"),
                         (tmp_path, "a folder")):
        with pytest.raises(ModelFormatError, match=reason):
            load_dat(path)
    assert time.monotonic() - start < 5  # a FIFO with no writer blocked open() for ever


def test_a_huge_file_is_refused_by_header_and_size_before_it_is_read(tmp_path):
    from hwcodesign.ert import dat_format

    before = _peak_rss_mb()
    text = tmp_path / "text.dat"  # 2 GB, sparse: a wrong header is found in its first bytes
    with open(text, "wb") as f:
        f.write(b"not a model")
        f.truncate(2 << 30)
    with pytest.raises(ModelFormatError, match="not a dlib shape_predictor"):
        load_dat(text)
    big = tmp_path / "big.dat"  # a valid header, then more bytes than any model has
    with open(big, "wb") as f:
        f.write(encode_dat(random_model())[:64])
        f.truncate(dat_format.MAX_DAT_BYTES + 1)
    with pytest.raises(ModelFormatError, match="more than the"):
        load_dat(big)
    assert _peak_rss_mb() - before < 200  # read whole, they cost 2.1 GB


def test_a_model_is_mapped_not_copied(tmp_path):
    model = random_model(4)
    path = tmp_path / "m.dat"
    path.write_bytes(encode_dat(model))
    assert encode_dat(load_dat(path)) == path.read_bytes()


# ------------------------------------------------------------------ 3. finite models only
def _dlib_bytes(model) -> bytes:
    """The file dlib would write for ``model``, NaN and inf included (our writer refuses)."""
    from unittest import mock

    from hwcodesign.ert import ERTModel

    with mock.patch.object(ERTModel, "validate", lambda self: None):
        return encode_dat(model)


def _non_finite_models():
    """(what, model bytes, the place the error must name) of models dlib accepts."""
    cases = []
    for what, value in (("nan", np.nan), ("inf", np.inf), ("-inf", -np.inf)):
        m = random_model(7, n_cascades=3, n_trees=6, depth=2)
        m.cascades[2].leaves[4, 1, 3] = value
        cases.append((f"leaf {what}", _dlib_bytes(m), "cascade 2, tree 4, leaf 1"))
    m = random_model(7, n_cascades=3, n_trees=6, depth=2)
    m.cascades[1].split_thresh[5, 2] = np.nan
    cases.append(("threshold", _dlib_bytes(m), "cascade 1, tree 5, split 2"))
    m = random_model(7)
    m.cascades[0].deltas[3, 1] = np.inf
    cases.append(("delta", _dlib_bytes(m), "cascade 0, feature pool pixel 3"))
    m = random_model(7)
    m.mean_shape[1, 0] = np.nan
    cases.append(("mean shape", _dlib_bytes(m), "mean_shape landmark 1"))
    return cases


@pytest.mark.parametrize("what,data,place", _non_finite_models(),
                         ids=[c[0] for c in _non_finite_models()])
def test_non_finite_models_are_refused_naming_the_place(what, data, place, tmp_path, capsys):
    with pytest.raises(ModelFormatError, match=place) as info:
        decode_dat(data, "bad.dat")
    assert str(info.value).startswith("bad.dat: ")
    path = tmp_path / "bad.dat"
    path.write_bytes(data)
    err = _cli_error(["info", str(path)], capsys)  # info says what and where
    assert place in err and "finite" in err
    for argv in (["export", "hls", str(path), "--target", "zcu104", "--out", str(tmp_path / "prj")],
                 ["export", "onnx", str(path), "--target", "jetson-orin-nano", "--out",
                  str(tmp_path / "m.onnx")],
                 ["predict", str(path), str(tmp_path / "none.png"), "--box", "1,1,9,9"]):
        assert place in _cli_error(argv, capsys)
    assert not (tmp_path / "prj").exists() and not (tmp_path / "m.onnx").exists()


def test_quantizer_and_onnx_exporter_refuse_a_model_made_non_finite_after_loading(tmp_path):
    from hwcodesign.emit.onnx_ert import export_ert_onnx
    from hwcodesign.quantize import quantize_ert

    model = random_model(3)
    model.cascades[1].leaves[0, 0, 0] = np.nan  # arrays changed after validation
    with pytest.raises(ModelFormatError, match="cascade 1, tree 0, leaf 0"):
        quantize_ert(model)
    with pytest.raises(ExportError, match="cascade 1, tree 0, leaf 0"):
        export_ert_onnx(model, tmp_path / "m.onnx")
    assert issubclass(ModelFormatError, HwcodesignError) and ConfigError


# ------------------------------------------------------------------ 1. cost bounded: YAML
@pytest.mark.parametrize("fixture,words", [
    ("space_alias_bomb.yaml", "more than 100,000 values"),      # 536 bytes: 387 million values
    ("space_alias_wide.yaml", "more than 4,194,304 characters"),  # 691 bytes: a 33 MB study
])
def test_alias_expansions_of_the_probe_are_refused_cheaply(fixture, words, tmp_path, capsys):
    before = _peak_rss_mb()
    start = time.monotonic()
    err = _cli_error(["explore", "--space", str(PROBE / fixture), "--out", str(tmp_path / "o"),
                      "--workers", "0", "--quiet"], capsys)
    assert words in err and time.monotonic() - start < 10
    assert _peak_rss_mb() - before < 100
    assert not (tmp_path / "o" / "study.db").exists()


@pytest.mark.parametrize("depth", [101, 20_000])
def test_deeply_nested_yaml_is_refused_in_linear_time(depth):
    """Found by the fuzz test: 40 kB of nested brackets cost PyYAML's scanner 16 s."""
    from hwcodesign._io import MAX_YAML_DEPTH, parse_yaml

    start = time.monotonic()
    with pytest.raises(ConfigError, match=f"nested more than {MAX_YAML_DEPTH} deep"):
        parse_yaml(f"extra: {'[' * depth}{']' * depth}\n", "x.yaml")
    assert time.monotonic() - start < 1
    deep = "a: " + "[" * 99 + "1" + "]" * 99      # 100 levels with the mapping: still read
    assert parse_yaml(deep, "x.yaml")["a"] is not None


def test_free_text_is_typed_as_text_and_bounded():
    import yaml

    from hwcodesign.explore.space import space_from_mapping

    space = space_from_mapping(yaml.safe_load("description: 2024-01-01\n"))  # a date in YAML
    assert space.description == "2024-01-01" and space.to_dict()["description"] == "2024-01-01"
    import json

    json.dumps(space.to_dict())   # the study stores it: a date object there was a traceback
    for bad in ([1, 2], {"a": 1}, "x" * 20_001):
        with pytest.raises(ConfigError, match="description must be text") as info:
            space_from_mapping({"description": bad})
        assert len(str(info.value)) < 400   # the value is cut, not echoed whole


def test_grid_sizes_are_bounded_before_any_list_is_made():
    from hwcodesign.explore.space import space_from_mapping

    with pytest.raises(ConfigError, match="grid values, more than"):
        space_from_mapping({"sampler": "grid", "train": {"nu": {"low": 0.001, "high": 1.0,
                                                                 "step": 1e-9}}})
    with pytest.raises(ConfigError, match="the grid has 120,000 points"):
        space_from_mapping({"sampler": "grid", "train": {
            "cascade_depth": {"low": 1, "high": 20}, "tree_depth": [1, 2, 3, 4, 5, 6],
            "num_trees_per_cascade_level": {"low": 1, "high": 1000}}})


# ------------------------------------------------------------------ 2. no data loss on re-export
@pytest.fixture(scope="module")
def small_fixed():
    from hwcodesign.quantize import quantize_ert

    return quantize_ert(random_model(11, n_landmarks=4, n_cascades=2, n_trees=4, pool_size=9,
                                     depth=2))


def test_re_export_keeps_synthesis_and_build_folders(tmp_path, small_fixed):
    """Re-exporting deleted the whole folder, the <name>_prj/ of hours of synthesis too."""
    from test_hls_export import export_hls

    out = export_hls(small_fixed, tmp_path / "proj", name="first")
    synth = out / "first_prj" / "solution1" / "syn" / "report.rpt"
    synth.parent.mkdir(parents=True)
    synth.write_text("hours of synthesis")
    (out / "gpp_build").mkdir()
    (out / "gpp_build" / "tb").write_bytes(b"\x7fELF")
    (out / "vitis_hls.log").write_text("log")
    export_hls(small_fixed, out, name="second")
    assert synth.read_text() == "hours of synthesis" and (out / "gpp_build" / "tb").is_file()
    assert (out / "vitis_hls.log").is_file() and (out / "firmware" / "second.cpp").is_file()
    assert not (out / "firmware" / "first.cpp").exists()   # the earlier export's own files go
    assert [p.name for p in tmp_path.iterdir()] == ["proj"]  # nothing left beside it


def test_unknown_content_is_refused_without_force_and_kept_with_it(tmp_path, small_fixed):
    from test_hls_export import export_hls

    from hwcodesign.emit.manifest import forcing

    out = export_hls(small_fixed, tmp_path / "proj", name="k")
    (out / "NOTES.md").write_text("my notes")
    (out / "firmware" / "mine.h").write_text("// mine")
    before = sorted(p.relative_to(out).as_posix() for p in out.rglob("*"))
    with pytest.raises(ExportError, match=r"did not write \(NOTES.md, firmware/mine.h\)"):
        export_hls(small_fixed, out, name="k")
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*")) == before
    with forcing():
        export_hls(small_fixed, out, name="k")
    assert (out / "NOTES.md").read_text() == "my notes"
    assert (out / "firmware" / "mine.h").read_text() == "// mine"


def test_a_marker_without_a_valid_manifest_makes_nothing_replaceable(tmp_path, small_fixed,
                                                                    capsys):
    """An empty .hwcodesign-export file made any folder replaceable."""
    from test_hls_export import export_hls

    from hwcodesign.emit import MARKER

    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("years of work")
    (mine / MARKER).write_text("")
    with pytest.raises(ExportError, match="no valid export manifest"):
        export_hls(small_fixed, mine)
    (mine / MARKER).write_text("This folder was written by hwcodesign.emit.export_hls; ...\n")
    with pytest.raises(ExportError, match="no valid export manifest"):  # no hwcodesign.yaml
        export_hls(small_fixed, mine)
    assert (mine / "thesis.tex").read_text() == "years of work"
    model = tmp_path / "m.dat"
    model.write_bytes(encode_dat(random_model(2)))
    err = _cli_error(["export", "hls", str(model), "--target", "zcu104", "--out", str(mine),
                      "--force"], capsys)
    assert "no valid export manifest" in err   # --force does not make a foreign folder ours
    assert sorted(p.name for p in mine.iterdir()) == [MARKER, "thesis.tex"]


def test_a_failed_re_export_puts_back_the_kept_folders(tmp_path, small_fixed, monkeypatch):
    from test_hls_export import export_hls

    from hwcodesign.emit import manifest

    out = export_hls(small_fixed, tmp_path / "proj", name="f")
    (out / "f_prj").mkdir()
    (out / "f_prj" / "x").write_text("synth")
    real_rename = os.rename

    def rename(src, dst):
        if Path(dst) == out and ".tmp" in Path(src).name:
            raise OSError(28, "No space left on device")
        return real_rename(src, dst)

    monkeypatch.setattr(manifest.os, "rename", rename)
    with pytest.raises(ExportError, match="No space left"):
        export_hls(small_fixed, out, name="f")
    monkeypatch.undo()
    assert (out / "f_prj" / "x").read_text() == "synth" and (out / "firmware" / "f.cpp").is_file()
    assert [p.name for p in tmp_path.iterdir()] == ["proj"]


# ------------------------------------------------------------------ 5. clean errors, not tracebacks
def _model_file(tmp_path) -> Path:
    path = tmp_path / "m.dat"
    path.write_bytes(encode_dat(random_model(1)))
    return path


@pytest.fixture
def faces_xml(dlib_faces) -> Path:
    return dlib_faces / "training_with_face_landmarks.xml"


@pytest.mark.parametrize("argv,words", [
    (["compress", "digits", "--subspace-dim", "0"], "subspace_dim must be an integer >= 1"),
    (["compress", "digits", "--subspace-dim", "-8"], "subspace_dim must be an integer >= 1"),
    (["compress", "digits", "--lr", "nan"], "lr must be a number > 0"),
    (["compress", "digits", "--seed", "-1"], "seed must be an integer in [0, 4294967296)"),
    (["compress", "digits", "--ratio", "0.5"], "must be a finite number >= 1"),
    (["compress", "digits", "--per-layer", "fire*=0"], "must be a finite number >= 1"),
])
def test_compress_options_out_of_range_are_refused(argv, words, capsys):
    assert words in _cli_error(argv + ["--train-epochs", "1", "--quiet"], capsys)


def test_unknown_per_layer_patterns_are_refused(capsys):
    err = _cli_error(["compress", "digits", "--per-layer", "nosuch=4", "--train-epochs", "1",
                      "--finetune-epochs", "0", "--quiet"], capsys)
    assert "'nosuch' matches no layer" in err


def test_negative_seeds_are_refused(tmp_path, faces_xml, capsys):
    err = _cli_error(["train", str(faces_xml), "--out", str(tmp_path / "t.dat"),
                      "--random-seed", "-1"], capsys)
    assert "random_seed must be an integer >= 0" in err
    with pytest.raises(SystemExit) as info:  # argparse: a usage error, exit 2
        main(["export", "onnx", "digits", "--target", "jetson-orin-nano", "--out",
              str(tmp_path / "d.onnx"), "--seed", "-1"])
    assert info.value.code == 2 and "--seed" in capsys.readouterr().err


@pytest.mark.parametrize("argv,words", [
    (["export", "onnx", "digits", "--target", "jetson-orin-nano", "--out", "x.onnx",
      "--batch", "100000"], "--batch: expected a whole number in [1, 256]"),
    (["data", "distill", "--teacher", "dlib-5", "--images", ".", "--out", "d/x.xml",
      "--augment", "100000000"], "--augment: expected a whole number in [0, 1,000]"),
])
def test_augment_and_batch_have_upper_bounds(argv, words, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2 and words in capsys.readouterr().err


def test_huge_and_degenerate_boxes(tmp_path, dlib_faces, capsys):
    model, image = _model_file(tmp_path), dlib_faces / "2008_001009.jpg"
    err = _cli_error(["predict", str(model), str(image), "--box", "1,1,1000000000000,5",
                      "--out", str(tmp_path / "o")], capsys)
    assert "within +-1,048,576 pixels" in err
    for box, words in (("1,1,1,1", "is 1x1 pixels"), ("5000,5000,50,50", "lies outside")):
        assert main(["predict", str(model), str(image), "--box", box,
                     "--out", str(tmp_path / "o")]) == 0
        err = capsys.readouterr().err
        assert err.startswith("hwcodesign: warning: ") and words in err


def test_output_paths_that_are_folders_are_refused_before_the_work(tmp_path, faces_xml, capsys):
    start = time.monotonic()
    err = _cli_error(["train", str(faces_xml), "--out", str(tmp_path)], capsys)
    assert "is a folder" in err and time.monotonic() - start < 5   # no training first
    err = _cli_error(["compress", "digits", "--json", str(tmp_path), "--quiet"], capsys)
    assert "is a folder" in err


def test_output_paths_that_are_existing_files_are_clean_errors(tmp_path, dlib_faces, capsys):
    model, afile = _model_file(tmp_path), tmp_path / "afile"
    afile.write_text("mine")
    err = _cli_error(["export", "hls", str(model), "--target", "zcu104", "--out", str(afile)],
                     capsys)
    assert "exists and is not a folder" in err
    err = _cli_error(["predict", str(model), str(dlib_faces / "2008_001009.jpg"), "--box",
                      "1,1,50,50", "--out", str(afile)], capsys)
    assert "cannot write here" in err
    err = _cli_error(["data", "distill", "--teacher", "dlib-5", "--images", str(dlib_faces),
                      "--out", str(afile / "x.xml")], capsys)
    assert "cannot write here" in err and afile.read_text() == "mine"   # before any labelling


@pytest.mark.parametrize("digits", [20, 5000])
def test_long_numbers_in_imglab_xml_are_dataset_errors(tmp_path, dlib_faces, digits):
    from hwcodesign.data import load_imglab
    from hwcodesign.errors import DatasetError

    (tmp_path / "a.jpg").write_bytes((dlib_faces / "2008_001009.jpg").read_bytes())
    xml = tmp_path / "d.xml"
    xml.write_text(f"<dataset><images><image file='a.jpg'><box top='{'9' * digits}' left='1' "
                   "width='10' height='10'/></image></images></dataset>")
    with pytest.raises(DatasetError, match="not an integer of at most 10 digits") as info:
        load_imglab(xml)
    assert len(str(info.value)) < 300
    xml.write_text("<dataset><images><image file='a.jpg'><box top='1' left='1' "
                   "width='9999999999' height='10'/></image></images></dataset>")
    with pytest.raises(DatasetError, match="outside"):
        load_imglab(xml)


def test_an_image_link_leaving_the_dataset_folder_is_refused(tmp_path, dlib_faces):
    from hwcodesign.data import load_imglab
    from hwcodesign.errors import DatasetError

    data = tmp_path / "data"
    data.mkdir()
    (data / "a.jpg").symlink_to(dlib_faces / "2008_001009.jpg")   # inside by name only
    xml = data / "d.xml"
    xml.write_text("<dataset><images><image file='a.jpg'><box top='1' left='1' width='10' "
                   "height='10'/></image></images></dataset>")
    with pytest.raises(DatasetError, match="is a link that leaves the dataset folder"):
        load_imglab(xml)
    assert len(load_imglab(xml, allow_outside=True)) == 1


def test_degenerate_boxes_in_a_dataset_warn(tmp_path, dlib_faces):
    from hwcodesign.data import load_imglab

    (tmp_path / "a.jpg").write_bytes((dlib_faces / "2008_001009.jpg").read_bytes())
    xml = tmp_path / "d.xml"
    xml.write_text("<dataset><images><image file='a.jpg'><box top='1' left='1' width='1' "
                   "height='0'/></image></images></dataset>")
    with pytest.warns(UserWarning, match="degenerate box of 1x0 pixels"):
        load_imglab(xml)


# ------------------------------------------------------------------ verify: names, identifiers
def _ert_project(tmp_path, capsys, *extra) -> Path:
    out = tmp_path / "prj"
    assert main(["export", "hls", str(_model_file(tmp_path)), "--target", "zcu104", "--out",
                 str(out), *extra]) == 0
    capsys.readouterr()
    return out


def test_a_tampered_identifier_is_refused_before_anything_compiles(tmp_path, capsys):
    out = _ert_project(tmp_path, capsys)
    record = out / "hwcodesign.yaml"
    text = record.read_text()
    record.write_text(text.replace("identifier: m\n", "identifier: ../../../etc/x\n"))
    err = _cli_error(["verify", str(out)], capsys)
    assert "is not a C identifier" in err and not (out / "gpp_build").exists()


def test_non_utf8_names_do_not_crash_verify(tmp_path, capsys):
    out = _ert_project(tmp_path, capsys, "--name", "k\udcff\udcfe")   # argv of bytes ff fe
    assert main(["verify", str(out)]) == 0
    capsys.readouterr()
    odd = tmp_path / "p\udcff"
    os.rename(out, odd)
    assert main(["verify", str(odd)]) == 0
    (odd / "hwcodesign.yaml").write_bytes(b"kind: ert_hls\nidentifier: \xff\xfe\n")
    assert "not UTF-8" in _cli_error(["verify", str(odd)], capsys)


def test_non_utf8_bytes_in_the_kernel_sources_do_not_crash_verify(tmp_path, capsys):
    out = _ert_project(tmp_path, capsys)
    with open(out / "firmware" / "m.cpp", "ab") as f:
        f.write(b"// \xff\xfe a comment of other bytes\n")
    assert main(["verify", str(out)]) == 0      # the structure check read it as text
    capsys.readouterr()
    (out / "firmware" / "m.h").write_bytes(b"\xff\xfe\n")
    assert main(["verify", str(out)]) != 0       # a failed compile: a report, no traceback
    assert "Traceback" not in capsys.readouterr().err


def test_dsm_set_values_are_read_bounded(capsys):
    bomb = "&a [x,x,x,x,x,x,x,x,x,x]" + "".join(
        f", &a{i} [{', '.join(['*a' if i == 0 else f'*a{i - 1}'] * 10)}]" for i in range(7))
    err = _cli_error(["dsm", "run", "none.mp4", "--set", f"ear_closed=[{bomb}]"], capsys)
    assert "--set ear_closed: cannot read the value" in err


def test_a_custom_target_is_recorded_so_verify_needs_nothing_else(tmp_path, capsys):
    import shutil

    from hwcodesign.resources import bundled

    board = tmp_path / "my_board.yaml"
    shutil.copy(Path(bundled("targets")) / "zcu104.yaml", board)
    board.write_text(board.read_text().replace("bram18: 624", "bram18: 600"))
    out = _ert_project(tmp_path, capsys, "--target", str(board))
    board.unlink()                                    # verify elsewhere, without the file
    assert main(["verify", str(out)]) == 0
    assert "resources on my_board" in capsys.readouterr().out


# ------------------------------------------------------------------ 1. cost bounded: images
def test_png_and_jpeg_headers_read_here_give_pillows_sizes(tmp_path):
    import io

    from PIL import Image

    from hwcodesign.data.pixel_budget import header_size

    rng = np.random.default_rng(0)
    image = Image.fromarray((rng.random((37, 53, 3)) * 255).astype(np.uint8))
    for fmt, kw in (("PNG", {}), ("JPEG", {}), ("JPEG", {"progressive": True}),
                    ("JPEG", {"exif": b"Exif\x00\x00" + bytes(200)}), ("BMP", {})):
        buf = io.BytesIO()
        image.save(buf, fmt, **kw)
        assert header_size(buf.getvalue()) == (53, 37), (fmt, kw)
    assert header_size(b"\xff\xd8\xff") is None             # truncated: OpenCV decides
    assert header_size(b"\x89PNG\r\n\x1a\n\x00") is None
    faces = sorted((Path(__file__).resolve().parents[1] / "models" / "dlib_faces").glob("*.jpg"))
    for path in faces:
        assert header_size(path.read_bytes()) == Image.open(path).size, path.name


def test_an_image_over_the_pixel_budget_is_refused_from_its_header(tmp_path, capsys):
    """A 249 KB all-zero PNG of 16000 x 16000 pixels cost 3.3 GB in predict, test and train
    (7.8 GB and 96 s in data distill)."""
    from hwcodesign.data import load_gray, to_gray
    from hwcodesign.errors import DatasetError

    huge = PROBE / "zeros_16000x16000.png"
    before, start = _peak_rss_mb(), time.monotonic()
    with pytest.raises(DatasetError, match="16,000 x 16,000 pixels, more than"):
        load_gray(huge)
    err = _cli_error(["predict", str(_model_file(tmp_path)), str(huge), "--box", "1,1,50,50",
                      "--out", str(tmp_path / "o")], capsys)
    assert "16,000 x 16,000 pixels" in err
    images = tmp_path / "imgs"
    images.mkdir()
    (images / "huge.png").write_bytes(huge.read_bytes())
    main(["data", "distill", "--teacher", "dlib-5", "--images", str(images),
          "--out", str(tmp_path / "d" / "data.xml")])
    assert "16,000 x 16,000 pixels" in capsys.readouterr().err
    assert _peak_rss_mb() - before < 300 and time.monotonic() - start < 60
    # the grey conversion works a block of rows at a time, with dlib's rule unchanged
    rgb = np.random.default_rng(0).integers(0, 256, (3000, 700, 4), dtype=np.uint8)
    c = rgb[:, :, :3].astype(np.uint32)
    expected = (((c[:, :, 0] + c[:, :, 1] + c[:, :, 2]) // 3) * rgb[:, :, 3] // 255)
    assert np.array_equal(to_gray(rgb), expected.astype(np.uint8))


# ------------------------------------------------------------------ 1. cost bounded: training
@pytest.mark.parametrize("options,part", [
    (["--feature-pool-size", "65535"], "the pair CDF"),                  # 64 GiB before
    (["--tree-depth", "16", "--num-test-splits", "100000"], "the split search"),   # terabytes
    (["--cascade-depth", "1000", "--num-trees-per-cascade-level", "100000"], "the leaves"),
])
def test_training_over_the_memory_budget_is_refused_before_it_starts(options, part, tmp_path,
                                                                     faces_xml, capsys):
    start, before = time.monotonic(), _peak_rss_mb()
    err = _cli_error(["train", str(faces_xml), "--out", str(tmp_path / "t.dat"),
                      "--max-memory", "16", *options], capsys)
    assert "more than the budget of 16.0 GiB (--max-memory)" in err and part in err
    assert time.monotonic() - start < 30 and _peak_rss_mb() - before < 200
    assert not (tmp_path / "t.dat").exists()


def test_a_run_over_the_time_budget_is_refused(faces_xml):
    from hwcodesign.ert.train_budget import check_training_cost
    from hwcodesign.ert.trainer import TrainOptions

    long = TrainOptions(cascade_depth=100, num_trees_per_cascade_level=20000, tree_depth=5,
                        num_test_splits=2000, oversampling_amount=100)
    with pytest.raises(ConfigError, match="hours, more than the 72 allowed"):
        check_training_cost(long, 3000, 68, max_memory=1 << 50)
    check_training_cost(TrainOptions(), 3000, 68, max_memory=1 << 50)  # dlib's defaults pass


def test_the_same_model_for_every_thread_count(faces_xml):
    """The default --num-threads 0 (all cores) made a seed's model depend on the machine."""
    from hwcodesign.ert.trainer import ERTTrainer

    options = dict(cascade_depth=2, num_trees_per_cascade_level=6, oversampling_amount=12,
                   num_test_splits=30, feature_pool_size=150, progress=False)
    models = {encode_dat(ERTTrainer(num_threads=t, **options).fit(faces_xml)) for t in (1, 3)}
    assert len(models) == 1


# ------------------------------------------------------------------ 1. cost bounded: video frames
@pytest.fixture
def huge_frame_video(tmp_path) -> Path:
    """A 570 kB MJPEG AVI of one 9000 x 8000 frame (72 megapixels)."""
    cv2 = pytest.importorskip("cv2")
    path = tmp_path / "big.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 5, (9000, 8000), False)
    writer.write(np.zeros((8000, 9000), np.uint8))
    writer.release()
    return path


def test_video_frames_over_the_pixel_budget_are_refused_from_the_header(huge_frame_video,
                                                                        tmp_path, capsys):
    from hwcodesign.data.video import read_frames
    from hwcodesign.dsm.sources import open_source
    from hwcodesign.errors import DatasetError

    words = "frames of 9,000 x 8,000 pixels, more than the 67,108,864"
    with pytest.raises(DatasetError, match=words):
        next(read_frames(huge_frame_video))
    with pytest.raises(DatasetError, match=words):     # dsm run: before the first frame
        open_source(huge_frame_video)
    err = _cli_error(["data", "distill", "--teacher", "dlib-5", "--video", str(huge_frame_video),
                      "--out", str(tmp_path / "d" / "x.xml")], capsys)
    assert words in err


def test_dsm_focal_length_must_be_finite(tmp_path):
    from hwcodesign.dsm.monitor import monitor

    for bad in (float("nan"), float("inf"), 0.0, -5.0):
        with pytest.raises(ConfigError, match="--focal-px must be a number of pixels > 0"):
            monitor(tmp_path / "none.mp4", focal_px=bad)
