"""export hls -> verify end to end: dlib's models and one we train, budgets, tampering."""

import pytest
import yaml

from hwcodesign.cli import main


def _verify(capsys, *args) -> tuple[int, str]:
    code = main(["verify", *args])
    return code, capsys.readouterr().out


@pytest.mark.parametrize("name", ["shape_predictor_5_face_landmarks.dat",
                                  "shape_predictor_68_face_landmarks.dat"])
def test_dlib_models_export_and_verify(dlib_model_path, dlib_faces, tmp_path, capsys, name):
    out = tmp_path / "proj"
    assert main(["export", "hls", str(dlib_model_path(name)), "--target", "zcu104",
                 "--out", str(out), "--leaf-storage", "ddr", "--trees-in-parallel", "4",
                 "--tb-data", str(dlib_faces / "testing_with_face_landmarks.xml")]) == 0
    assert "fits: yes" in capsys.readouterr().out
    code, text = _verify(capsys, str(out), "--latency-budget-ms", "100", "--mac-budget", "1e6")
    assert code == 0, text
    assert "PASS  csim vs emulator" in text and "25 faces" in text
    assert "PASS  cost = counts" in text and "result: all checks passed" in text
    config = yaml.safe_load((out / "hwcodesign.yaml").read_text())
    assert config["design"]["leaf_storage"] == "ddr"
    # budgets that cannot be met, and a board too small, fail with exit code 1
    code, text = _verify(capsys, str(out), "--latency-budget-ms", "1e-6", "--mac-budget", "10",
                         "--target", "ultra96v2")
    assert code == 1
    assert "FAIL  latency" in text and "FAIL  MACs" in text and "result: FAILED" in text


def test_trained_model_exports_and_verifies(dlib_faces, tmp_path, capsys):
    model = tmp_path / "small.dat"
    assert main(["train", str(dlib_faces / "training_with_face_landmarks.xml"), "--out",
                 str(model), "--cascade-depth", "3", "--num-trees-per-cascade-level", "40",
                 "--tree-depth", "3", "--oversampling-amount", "5", "--quiet"]) == 0
    quant = tmp_path / "q.yaml"
    quant.write_text("leaf_bits: 12\nacc_overflow: wrap\n")
    out = tmp_path / "proj"
    assert main(["export", "hls", str(model), "--quant", str(quant), "--target", "kv260",
                 "--out", str(out), "--name", "driver cam; rm -rf /", "--leaf-storage",
                 "bram"]) == 0
    capsys.readouterr()
    code, text = _verify(capsys, str(out))
    assert code == 0, text
    config = yaml.safe_load((out / "hwcodesign.yaml").read_text())
    assert config["quant_spec"]["leaf_bits"] == 12
    ident = config["identifier"]
    assert ident.replace("_", "").isalnum() and (out / "firmware" / f"{ident}.cpp").is_file()


def test_tampered_projects_fail(dlib_model_path, tmp_path, capsys):
    out = tmp_path / "proj"
    assert main(["export", "hls", str(dlib_model_path("shape_predictor_5_face_landmarks.dat")),
                 "--target", "zcu102", "--out", str(out), "--leaf-storage", "ddr"]) == 0
    capsys.readouterr()
    expected = out / "tb_data" / "expected.bin"
    data = bytearray(expected.read_bytes())
    data[-1] ^= 0x01  # one bit of one landmark
    expected.write_bytes(bytes(data))
    code, text = _verify(capsys, str(out))
    assert code == 1 and "FAIL  csim vs emulator" in text and "1 of" in text
    expected.write_bytes(bytes(data[:-1]) + bytes([data[-1] ^ 0x01]))
    config_path = out / "hwcodesign.yaml"
    config = yaml.safe_load(config_path.read_text())
    config["emulator_counts_per_face"]["leaf_adds"] += 1
    config_path.write_text(yaml.safe_dump(config))
    code, text = _verify(capsys, str(out))
    assert code == 1 and "FAIL  cost = counts" in text and "leaf_adds" in text
    config_path.write_text("kind: something else\n")
    assert main(["verify", str(out)]) == 2
    err = capsys.readouterr().err
    assert "not a project written by hwcodesign export" in err and "'something else'" in err
    assert main(["verify", str(tmp_path / "nothing")]) == 2


def test_export_refuses_gpu_targets_and_bad_specs(dlib_model_path, tmp_path, capsys):
    model = str(dlib_model_path("shape_predictor_5_face_landmarks.dat"))
    assert main(["export", "hls", model, "--target", "jetson-tx2", "--out",
                 str(tmp_path / "p")]) == 2
    assert "needs an FPGA target" in capsys.readouterr().err
    bad = tmp_path / "q.yaml"
    bad.write_text("leaf_bits: 99\n")
    assert main(["export", "hls", model, "--target", "zcu104", "--quant", str(bad), "--out",
                 str(tmp_path / "p")]) == 2
    assert "leaf_bits must be an integer in [4, 24], got 99" in capsys.readouterr().err
    assert not (tmp_path / "p").exists()
    assert main(["verify", str(tmp_path), "--latency-budget-ms", "-3"]) == 2


def test_resources_and_mac_checks_fail_on_a_small_board(tmp_path, capsys):
    """Leaves in URAM fit the ZCU104 but not the Ultra96-V2 (no URAM); a MAC budget one below
    the count fails, the count itself passes: exit 1 and the FAIL rows, the csim row still
    passing."""
    import re

    from hwcodesign.ert import random_model, save_dat

    model = tmp_path / "m.dat"
    save_dat(random_model(2, n_landmarks=5, n_cascades=2, n_trees=6, depth=3, pool_size=20),
             model)
    out = tmp_path / "proj"
    assert main(["export", "hls", str(model), "--target", "zcu104", "--out", str(out),
                 "--leaf-storage", "uram"]) == 0
    capsys.readouterr()
    code, text = _verify(capsys, str(out))
    assert code == 0 and "PASS  resources on zcu104" in text, text
    macs = int(re.search(r"PASS  MACs +([\d,]+) per face", text).group(1).replace(",", ""))
    code, text = _verify(capsys, str(out), "--mac-budget", str(macs))
    assert code == 0, text
    code, text = _verify(capsys, str(out), "--target", "ultra96v2", "--mac-budget",
                         str(macs - 1))
    assert code == 1 and "result: FAILED" in text
    assert re.search(r"FAIL  MACs +[\d,]+ per face, budget", text), text
    assert re.search(r"FAIL  resources on ultra96v2 +uram: needs \d+, ultra96v2 has 0", text)
    assert "PASS  csim vs emulator" in text and "PASS  cost = counts" in text
