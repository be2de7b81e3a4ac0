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


def _small_project(tmp_path, **design):
    from hwcodesign.cost import HLSDesign, load_target
    from hwcodesign.ert.model import random_model
    from hwcodesign.pipeline import export_verified
    from hwcodesign.quantize import quantize_ert

    fixed = quantize_ert(random_model(4, n_landmarks=5, n_cascades=2, n_trees=9, depth=3,
                                      pool_size=12))
    path, est = export_verified(fixed, tmp_path / "proj", target=load_target("zcu104"),
                                design=HLSDesign(**design))
    return path, est


def _edit(path, old, new):
    text = path.read_text()
    assert old in text, old
    path.write_text(text.replace(old, new, 1))


def test_verify_holds_the_kernel_to_the_emulator_counts_and_structure(tmp_path, capsys):
    """verify re-derives the landmarks and the counts from the model the kernel loads, and reads
    the structure back from the emitted declarations: a kernel edited behind the exporter's
    back fails, even with tb_data/expected.bin rewritten to match it."""
    from hwcodesign.emit import tb_data
    from hwcodesign.verify import csim

    path, _ = _small_project(tmp_path, trees_in_parallel=2, leaf_storage="bram")
    code, text = _verify(capsys, str(path))
    assert code == 0, text
    assert "PASS  cost = structure" in text and "PASS  cost = counts" in text
    kernel = path / "firmware" / "ert_predictor.cpp"
    original = kernel.read_text()
    # a schedule that is not the estimated one
    _edit(kernel, "#pragma HLS PIPELINE II=1\n#pragma HLS LOOP_TRIPCOUNT max=12",
          "#pragma HLS PIPELINE II=2\n#pragma HLS LOOP_TRIPCOUNT max=12")
    code, text = _verify(capsys, str(path))
    assert code == 1 and "FAIL  cost = structure" in text and "loop PIXELS" in text
    # the kernel counting other operations than it performs
    kernel.write_text(original)
    _edit(kernel, "HWC_COUNT(feature_macs, 6);", "HWC_COUNT(feature_macs, 5);")
    code, text = _verify(capsys, str(path))
    assert code == 1 and "FAIL  cost = counts" in text
    assert "the kernel's counters in feature_macs" in text
    # other arithmetic, and expected.bin rewritten to what that kernel computes
    kernel.write_text(original)
    _edit(path / "firmware" / "ert_predictor.h", "constexpr int OUT_SHIFT = SHAPE_FRAC - OUT_FRAC;",
          "constexpr int OUT_SHIFT = SHAPE_FRAC - OUT_FRAC + 1;")
    wrong = csim.KernelLibrary(path).predict_many(tb_data.read_faces(path / "tb_data" /
                                                                      "faces.bin"))
    (path / "tb_data" / "expected.bin").write_bytes(tb_data.write_landmarks(wrong))
    code, text = _verify(capsys, str(path))
    assert code == 1 and "FAIL  csim vs emulator" in text
    assert "not what the emulator computes" in text


FAKE_VITIS = """#!{python}
import pathlib, re, sys
top = re.search(r"set top +(\\w+)", pathlib.Path("build.tcl").read_text()).group(1)
report = pathlib.Path(f"{{top}}_prj/solution1/syn/report/csynth.xml")
report.parent.mkdir(parents=True, exist_ok=True)
report.write_text('''<profile><UserAssignments><TopModelName>{{}}</TopModelName>
<TargetClockPeriod>3.33</TargetClockPeriod></UserAssignments><PerformanceEstimates>
<SummaryOfTimingAnalysis><EstimatedClockPeriod>2.9</EstimatedClockPeriod>
</SummaryOfTimingAnalysis><SummaryOfOverallLatency><Best-caseLatency>900</Best-caseLatency>
<Worst-caseLatency>1200</Worst-caseLatency><Interval-max>1201</Interval-max>
</SummaryOfOverallLatency></PerformanceEstimates><AreaEstimates><Resources>
<BRAM_18K>2</BRAM_18K><DSP>{dsps}</DSP><FF>{ffs}</FF><LUT>{luts}</LUT><URAM>0</URAM>
</Resources></AreaEstimates></profile>'''.format(top))
print("stand-in vitis_hls ran", sys.argv[1:])
"""


def test_verify_vitis_and_calibrate_with_a_stand_in_vitis_hls(tmp_path, capsys, monkeypatch):
    """verify --vitis runs vitis_hls -f build.tcl (here a stand-in that writes a csynth.xml),
    prints the report beside the estimate; calibrate fits the constants to such reports."""
    import sys

    from hwcodesign.cost import estimate
    from hwcodesign.cost.calibration import load_calibration

    path, est = _small_project(tmp_path, leaf_storage="bram")
    luts, ffs, dsps = 2 * est.resources["luts"], 3 * est.resources["ffs"], est.resources["dsps"]
    fake = tmp_path / "bin" / "vitis_hls"
    fake.parent.mkdir()
    fake.write_text(FAKE_VITIS.format(python=sys.executable, luts=luts, ffs=ffs, dsps=dsps))
    fake.chmod(0o755)
    monkeypatch.setenv("PATH", f"{fake.parent}:{__import__('os').environ['PATH']}")
    code, text = _verify(capsys, str(path), "--vitis")
    assert code == 0, text
    assert "PASS  vitis csim + csynth" in text and "csynth" in text and "cycles per face" in text
    assert f"{luts:,}" in text
    out = tmp_path / "cal" / "zcu104.yaml"
    out.parent.mkdir()
    assert main(["calibrate", str(path), "--target", "zcu104", "--out", str(out)]) == 0
    assert "calibration of zcu104 (1 reports)" in capsys.readouterr().out
    constants = load_calibration("zcu104", out)
    assert constants.calibrated and constants.dsp_scale == pytest.approx(1.0)
    monkeypatch.setenv("HWCODESIGN_CALIBRATION_DIR", str(out.parent))
    fitted = estimate(est.dims, est.widths, est.design, "zcu104")
    assert fitted.constants.calibrated and fitted.to_dict()["calibrated"] is True
    assert abs(fitted.resources["luts"] - luts) < abs(est.resources["luts"] - luts)
    monkeypatch.setenv("PATH", "/nonexistent")
    assert main(["verify", str(path), "--vitis"]) == 2
    assert "vitis_hls is not on PATH" in capsys.readouterr().err
