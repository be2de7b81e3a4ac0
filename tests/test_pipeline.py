"""The flows of ``hwcodesign.pipeline`` and the choice of a backend by what an artifact is:
model sources read from their content, ``verify`` by the kind a project records, not by any
file name; the CLI's one error -> exit-code mapping."""

from __future__ import annotations

import os
import shutil
import zipfile

import pytest

from hwcodesign.cli import exit_code, main
from hwcodesign.errors import ConfigError, NoFaceError, VerifyError
from hwcodesign.ert import encode_dat, random_model
from hwcodesign.pipeline.sources import model_source
from hwcodesign.verify import artifact_kind

needs_gxx = pytest.mark.skipif(shutil.which(os.environ.get("CXX") or "g++") is None,
                               reason="g++ is needed to compile the exported kernels")


def test_model_source_reads_the_content_not_the_suffix(tmp_path):
    dat = tmp_path / "model.pt"  # a dlib model under a checkpoint's suffix
    dat.write_bytes(encode_dat(random_model(1)))
    assert model_source(dat) == "ert"
    archive = tmp_path / "weights.dat"  # a zip archive (what torch.save writes) as .dat
    with zipfile.ZipFile(archive, "w") as z:
        z.writestr("archive/data.pkl", b"")
    assert model_source(archive) == "checkpoint"
    folder = tmp_path / "ck"
    folder.mkdir()
    (folder / "checkpoint.pt").write_bytes(archive.read_bytes())
    assert model_source(folder) == "checkpoint"
    assert model_source("dlib-68") == "ert"
    assert model_source("mtcnn-pnet") == model_source("MTCNN_PNet") == "zoo"
    assert model_source("digits") == "zoo"
    with pytest.raises(ConfigError, match="not found"):
        model_source(tmp_path / "missing.dat")
    with pytest.raises(ConfigError, match="without a checkpoint.pt"):
        model_source(tmp_path)


@needs_gxx
def test_verify_follows_the_recorded_kind(tmp_path, capsys):
    model = tmp_path / "m.dat"
    model.write_bytes(encode_dat(random_model(4, n_landmarks=3, n_cascades=2, n_trees=4,
                                              depth=2, pool_size=6)))
    project = tmp_path / "looks_like.onnx"  # a folder named like a file of another kind
    assert main(["export", "hls", str(model), "--target", "zcu104", "--out",
                 str(project)]) == 0
    capsys.readouterr()
    assert artifact_kind(project) == "ert_hls"
    assert main(["verify", str(project)]) == 0
    assert "PASS  csim vs emulator" in capsys.readouterr().out
    # a file is an ONNX model whatever its name; one that is not says so
    fake = tmp_path / "kernel.onnx"
    fake.write_bytes(b"not a protobuf")
    assert artifact_kind(fake) == "onnx"
    pytest.importorskip("onnx")
    assert main(["verify", str(fake)]) == 2
    assert "not a readable ONNX model" in capsys.readouterr().err
    with pytest.raises(VerifyError, match="no such project"):
        artifact_kind(tmp_path / "nothing")


def test_export_hls_of_a_zoo_cnn_says_what_to_do(tmp_path, capsys):
    assert main(["export", "hls", "mtcnn-pnet", "--target", "zcu104", "--out",
                 str(tmp_path / "p")]) == 2
    assert "--layer" in capsys.readouterr().err
    assert not (tmp_path / "p").exists()


def test_one_mapping_from_errors_to_exit_codes():
    assert exit_code(ConfigError("bad")) == (2, "hwcodesign: error: bad")
    assert exit_code(NoFaceError("none"))[0] == 3
    assert exit_code(KeyboardInterrupt()) == (130, "hwcodesign: interrupted")
    code, message = exit_code(MemoryError())
    assert code == 2 and "out of memory" in message and "\n" not in message
    with pytest.raises(ZeroDivisionError):  # a bug is not a user error: it is raised
        exit_code(ZeroDivisionError())
