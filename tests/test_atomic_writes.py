"""Every writer under a failure injected mid-write: the previous file (or folder) is left byte
for byte as it was, and no temporary is left behind.

:func:`fail_write` arms a failure of the n-th low-level write from then on: half of the data
is written, then ``OSError(ENOSPC)`` is raised.  It covers the writes of
:mod:`hwcodesign._io`'s temporary files (every ``atomic_*`` helper) and ``Path.write_bytes`` /
``Path.write_text`` (the folder writers fill a temporary folder with those).  Each case writes
version 0, snapshots the folder, fails the write of version 1, and compares; then it writes
version 1 without the failure and checks the folder did change (so the comparison can fail).
"""

from __future__ import annotations

import errno
import json
import os
from pathlib import Path

import numpy as np
import pytest

from hwcodesign import _io
from hwcodesign.errors import HwcodesignError

INJECTED = "No space left on device (injected)"


class _Injector:
    """Counts low-level writes once armed; the n-th one writes half its data and raises."""

    def __init__(self):
        self.left = None

    def arm(self, n: int = 1) -> None:
        self.left = n

    def disarm(self) -> None:
        self.left = None

    def hit(self) -> bool:
        if self.left is None:
            return False
        self.left -= 1
        if self.left == 0:
            self.left = None
            return True
        return False


class _FailingFile:
    """A file object whose writes go through the injector."""

    def __init__(self, f, injector):
        self._f, self._injector = f, injector

    def write(self, data):
        if self._injector.hit():
            self._f.write(data[: len(data) // 2])
            raise OSError(errno.ENOSPC, INJECTED)
        return self._f.write(data)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._f.close()
        return False

    def __getattr__(self, name):
        return getattr(self._f, name)


class _OsForIo:
    """``os`` as hwcodesign._io sees it: the same, except that fdopen's files can fail."""

    def __init__(self, injector):
        self._injector = injector

    def fdopen(self, fd, *args, **kwargs):
        return _FailingFile(os.fdopen(fd, *args, **kwargs), self._injector)

    def __getattr__(self, name):
        return getattr(os, name)


@pytest.fixture
def fail_write(monkeypatch):
    """``fail_write(n)`` arms the failure of the n-th low-level write from now on."""
    injector = _Injector()
    monkeypatch.setattr(_io, "os", _OsForIo(injector))
    write_bytes, write_text = Path.write_bytes, Path.write_text

    def failing_bytes(self, data):
        if injector.hit():
            write_bytes(self, data[: len(data) // 2])
            raise OSError(errno.ENOSPC, INJECTED)
        return write_bytes(self, data)

    def failing_text(self, data, *args, **kwargs):
        if injector.hit():
            write_text(self, data[: len(data) // 2], *args, **kwargs)
            raise OSError(errno.ENOSPC, INJECTED)
        return write_text(self, data, *args, **kwargs)

    monkeypatch.setattr(Path, "write_bytes", failing_bytes)
    monkeypatch.setattr(Path, "write_text", failing_text)
    return injector


def snapshot(folder: Path, skip=()) -> dict:
    """Every file and folder under ``folder`` (hidden ones too): path -> bytes (None for a
    folder); paths through a name in ``skip`` are left out."""
    out = {}
    for p in sorted(folder.rglob("*")):
        rel = p.relative_to(folder)
        if not skip or not set(rel.parts) & set(skip):
            out[rel.as_posix()] = None if p.is_dir() else p.read_bytes()
    return out


def check_failed_write(folder: Path, write, fail_write, *, at: int = 1, skip=()) -> None:
    """Version 0 written, version 1 failing at its ``at``-th write: ``folder`` unchanged;
    version 1 written without the failure: ``folder`` changed."""
    write(0)
    before = snapshot(folder, skip)
    fail_write.arm(at)
    with pytest.raises((OSError, HwcodesignError), match="injected"):
        write(1)
    assert fail_write.left is None, "the writer made fewer low-level writes than that"
    assert snapshot(folder, skip) == before
    write(1)
    assert snapshot(folder, skip) != before


# ----------------------------------------------------------------------------- single files
def _save_dat(folder):
    from hwcodesign.ert import random_model, save_dat

    return lambda v: save_dat(random_model(v), folder / "m.dat")


def _quant_spec(folder):
    from hwcodesign.quantize import QuantSpec

    return lambda v: QuantSpec(leaf_bits=8 + v).save(folder / "q.yaml")


def _imglab(folder):
    from hwcodesign.data import FaceSample
    from hwcodesign.data.imglab import save_imglab

    (folder / "a.jpg").write_bytes(b"not read")
    return lambda v: save_imglab([FaceSample(folder / "a.jpg", (1, 2, 30 + v, 40),
                                             np.full((3, 2), 5.0 + v))], folder / "faces.xml")


def _ced_plot(folder):
    from hwcodesign.ert.metrics import plot_ced

    return lambda v: plot_ced({"m": np.linspace(0.01, 0.05 + 0.01 * v, 9)}, folder / "ced.png")


def _onnx_file(folder):
    pytest.importorskip("onnx")
    from onnx import TensorProto, helper

    from hwcodesign.emit.onnx_cnn import save_onnx

    def write(v):
        x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 2 + v])
        y = helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, 2 + v])
        graph = helper.make_graph([helper.make_node("Relu", ["x"], ["y"])], f"g{v}", [x], [y])
        save_onnx(helper.make_model(graph), folder / "m.onnx")

    return write


def _ert_onnx(folder):
    pytest.importorskip("onnx")
    from hwcodesign.emit.onnx_ert import export_ert_onnx
    from hwcodesign.ert import random_model

    return lambda v: export_ert_onnx(random_model(v, n_trees=3), folder / "ert.onnx")


def _stage_plot(folder):
    pytest.importorskip("torch")
    from hwcodesign.cnn.stagewise import StageReport, StageRow, plot_reports

    def write(v):
        report = StageReport("vq", {"ratio": 4}, [StageRow(0, [], 0.9, 100, 1.0),
                                                  StageRow(1, ["a"], 0.8 - 0.1 * v, 50, 2.0)])
        plot_reports([report], folder / "stages.png")

    return write


SINGLE = {"save_dat": _save_dat, "QuantSpec.save": _quant_spec, "save_imglab": _imglab,
          "plot_ced": _ced_plot, "save_onnx": _onnx_file, "export_ert_onnx": _ert_onnx,
          "plot_reports": _stage_plot}


@pytest.mark.parametrize("name", SINGLE)
def test_a_failed_write_keeps_the_previous_file(tmp_path, fail_write, name):
    check_failed_write(tmp_path, SINGLE[name](tmp_path), fail_write)


def test_the_injection_reaches_a_plain_write(tmp_path, fail_write):
    """The harness itself: a non-atomic write under the same injection leaves a torn file (what
    the tests above would see if a writer wrote in place)."""
    target = tmp_path / "plain.txt"
    target.write_text("old contents")
    fail_write.arm(1)
    with pytest.raises(OSError, match="injected"):
        target.write_text("new contents!")
    assert target.read_text() == "new co"


# ----------------------------------------------------------------------------- folders
def _hls_ert(folder):
    from hwcodesign.cost import HLSDesign, load_target
    from hwcodesign.ert import random_model
    from hwcodesign.pipeline import export_verified
    from hwcodesign.quantize import quantize_ert

    fixed = [quantize_ert(random_model(v, n_landmarks=3, n_cascades=2, n_trees=4, depth=2,
                                       pool_size=8)) for v in (0, 1)]
    target = load_target("zcu104")
    return lambda v: export_verified(fixed[v], folder / "proj", target=target,
                                     design=HLSDesign())


def _hls_conv(folder):
    pytest.importorskip("torch")
    from test_hls_conv import random_layer

    from hwcodesign.pipeline import export_verified_conv
    from hwcodesign.quantize.fixed_conv import ConvQuantSpec, quantize_conv

    fixed = [quantize_conv(random_layer("vq", n=4, m=2, kernel=(2, 2), sub=2, k=2, seed=v),
                           ConvQuantSpec()) for v in (0, 1)]
    return lambda v: export_verified_conv(fixed[v], folder / "proj", input_size=(4, 4))


def _explore_results(folder):
    import optuna
    from test_explore import _space

    from hwcodesign.explore.report import write_results
    from hwcodesign.explore.space import space_from_mapping

    space = space_from_mapping(_space())
    study = optuna.create_study(directions=space.directions())

    def write(v):
        metrics = {"nme_fixed": 0.1 + v, "nme_float": 0.1, "latency_ms": 1.0, "bram18": 10,
                   "uram": 0, "dsps": 1, "luts": 1, "model_bytes": 1, "macs": 1}
        study.add_trial(optuna.create_trial(
            values=[0.1 + v, 1.0, 10],
            user_attrs={"config": {"train.cascade_depth": 2, "quant.leaf_bits": 8,
                                   "hls.trees_in_parallel": 1, "hls.leaf_storage": "bram"},
                        "result": {"metrics": metrics, "timings": {"train": 0.5},
                                   "feasible": True, "violations": []}}))
        write_results(study, space, folder)

    return write


#: writer, and the folder it writes
FOLDERS = {"export_hls": (_hls_ert, "proj"), "export_verified_conv": (_hls_conv, "proj"),
           "write_results": (_explore_results, "results")}


@pytest.mark.parametrize("name", FOLDERS)
def test_a_failed_folder_write_keeps_the_previous_folder(tmp_path, fail_write, name):
    """First, middle and last write of the folder's files (their count measured here)."""
    make, sub = FOLDERS[name]
    write = make(tmp_path)
    write(0)
    fail_write.arm(10**6)
    write(1)
    writes = 10**6 - fail_write.left
    fail_write.disarm()
    files = [p for p in (tmp_path / sub).rglob("*") if p.is_file()]
    assert writes >= len(files) >= 4, writes
    for at in (1, writes // 2, writes):
        check_failed_write(tmp_path, write, fail_write, at=at)


def test_a_failed_stage_checkpoint_keeps_the_previous_one(tmp_path, fail_write):
    """A stage-wise run's checkpoint after stage 1, then stage 2 failing to save.  A failure in
    report.json (written first) keeps both files of stage 1; one in checkpoint.pt keeps stage
    1's checkpoint, and the rerun resumes from it, redoes stage 2 and leaves both files at
    stage 2 (with checkpoint.pt written first, report.json stayed at stage 1)."""
    torch = pytest.importorskip("torch")
    from test_hls_conv import _Net

    from hwcodesign.cnn.stagewise import StagewiseCompressor, read_checkpoint

    ck = tmp_path / "ck"

    def run(stages):
        torch.manual_seed(0)
        loader = [(torch.randn(4, 8, 5, 5), torch.randint(0, 2, (4,)))]
        StagewiseCompressor("vq", 4, subspace_dim=2, finetune_epochs=0, checkpoint_dir=ck,
                            progress=False, n_init=1, max_iter=3).run(
            _Net(), [["features.0"], ["head"]], loader, lambda model: 0.5, max_stages=stages)

    def stages_done():
        report = json.loads((ck / "report.json").read_text())
        meta = read_checkpoint(ck / "checkpoint.pt")["meta"]
        return len(report["rows"]) - 1, len(meta["report"]["rows"]) - 1

    run(1)
    stage1 = snapshot(ck)
    assert set(stage1) == {"checkpoint.pt", "report.json"} and stages_done() == (1, 1)
    for at in (1, 2):
        fail_write.arm(at)
        with pytest.raises(OSError, match="injected"):
            run(2)
        now = snapshot(ck)
        assert now == stage1 if at == 1 else (set(now) == set(stage1) and
                                              now["checkpoint.pt"] == stage1["checkpoint.pt"])
    run(2)
    assert stages_done() == (2, 2)


def test_a_failed_explore_start_keeps_the_space_file(tmp_path, fail_write, dlib_faces):
    """``space.yaml`` of a results folder (the study database is SQLite's, not ours)."""
    from test_explore import _space

    from hwcodesign.explore.run import explore
    from hwcodesign.explore.space import space_from_mapping

    data = {"train": str(dlib_faces / "training_with_face_landmarks.xml"),
            "validation": str(dlib_faces / "testing_with_face_landmarks.xml")}

    def write(v):
        explore(space_from_mapping(_space(name=f"s{v}", data=data)), tmp_path, workers=0,
                progress=False)

    # the study database is SQLite's; results/ is written after space.yaml (tested above)
    check_failed_write(tmp_path, write, fail_write,
                       skip=("study.db", "study.db-wal", "study.db-shm", "results"))


def test_failed_predict_outputs_keep_the_previous_ones(tmp_path, fail_write, dlib_faces,
                                                      dlib_model_path):
    """``predict``'s PNG and JSON: a failure in the PNG keeps both; one in the JSON (written
    second) keeps the previous JSON whole."""
    from hwcodesign.cli.landmarks import predict_to_files

    image = dlib_faces / "2008_002506.jpg"
    model = str(dlib_model_path("shape_predictor_5_face_landmarks.dat"))

    def write(v):
        predict_to_files(model, image, [(100 + v, 60, 200, 160)], "auto", tmp_path)

    write(0)
    before = snapshot(tmp_path)
    fail_write.arm(1)
    with pytest.raises(OSError, match="injected"):
        write(1)
    assert snapshot(tmp_path) == before
    fail_write.arm(2)
    with pytest.raises(OSError, match="injected"):
        write(1)
    after = snapshot(tmp_path)
    assert set(after) == set(before)
    json_name = "2008_002506_landmarks.json"
    assert after[json_name] == before[json_name]


def test_a_failed_test_report_keeps_the_previous_json(tmp_path, fail_write, dlib_faces,
                                                     dlib_model_path, capsys):
    """``test --json``: the metrics file of an earlier run stays as it was."""
    from hwcodesign.cli import main

    model = str(dlib_model_path("shape_predictor_68_face_landmarks.dat"))

    def write(v):
        data = dlib_faces / ("testing_with_face_landmarks.xml",
                             "training_with_face_landmarks.xml")[v]
        assert main(["test", model, str(data), "--json", str(tmp_path / "metrics.json")]) == 0

    check_failed_write(tmp_path, write, fail_write)
    capsys.readouterr()


def test_a_failed_export_from_a_study_keeps_the_previous_project(tmp_path, fail_write,
                                                                 dlib_faces):
    """``export study DIR``: the HLS project and its ``explore_trial.json``, written last."""
    from test_explore import _space

    from hwcodesign.explore.export import export_trial
    from hwcodesign.explore.report import write_results
    from hwcodesign.explore.space import space_from_mapping
    from hwcodesign.explore.study import default_storage_url, open_study, run_worker

    data = {"train": str(dlib_faces / "training_with_face_landmarks.xml"),
            "validation": str(dlib_faces / "testing_with_face_landmarks.xml")}
    space = space_from_mapping(_space(trials=2, data=data, sampler="grid",
                                      quant={"leaf_bits": 8},
                                      hls={"trees_in_parallel": 1, "leaf_storage": "bram"}))
    study_dir = tmp_path / "study"
    study, space = open_study(space, default_storage_url(study_dir), None)
    run_worker(study, space, out_dir=study_dir)
    write_results(study, space, study_dir)
    out = tmp_path / "out"
    out.mkdir()
    def write(v):
        export_trial(study_dir, str(v), out / "proj")

    write(0)
    fail_write.arm(10**6)
    write(1)
    writes = 10**6 - fail_write.left
    fail_write.disarm()
    for at in (1, writes):
        check_failed_write(out, write, fail_write, at=at)
