"""Evaluation against ground truth: both matching rules on hand-made intervals, the ``.tag``
reader on a hand-written file, the figures of a scripted session, the CLI's errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hwcodesign.cli import main
from hwcodesign.dsm.evaluate import (
    Truth,
    count_matches,
    evaluate,
    load_truth,
    match_intervals,
    prediction_from_records,
)
from hwcodesign.dsm.tagfile import read_tag
from hwcodesign.errors import DatasetError

TAG = """#an Eyeblink8-style file, written by hand
#fps: 10
#start
0:-1:X:X:X:X:X:10:10:50:50:1:2:3:4:5:6:7:8
1:-1:X:X:X:X:X:10:10:50:50:1:2:3:4:5:6:7:8
2:1:X:X:X:X:X:10:10:50:50:1:2:3:4:5:6:7:8
3:1:X:C:X:C:X:10:10:50:50:1:2:3:4:5:6:7:8
4:1:X:C:X:C:X:10:10:50:50:1:2:3:4:5:6:7:8
5:1:X:X:X:X:X:10:10:50:50:1:2:3:4:5:6:7:8
6:-1:X:X:X:X:X:10:10:50:50:1:2:3:4:5:6:7:8
 7 : 2 : N : X : X : C : N
8:2:X:X:X:X:X
9:-1:X:X:X:X:X
#end
"""


def test_tag_reader_on_a_hand_written_file(tmp_path):
    path = tmp_path / "hand.tag"
    path.write_text(TAG)
    tag = read_tag(path)
    assert tag.frames.tolist() == list(range(10))
    assert tag.blinks() == [(1, 2, 5), (2, 7, 8)]
    assert tag.closed.tolist() == [False] * 3 + [True, True] + [False] * 5
    assert tag.right_closed[7] and not tag.left_closed[7] and tag.nonfrontal[7]
    assert tag.right_hidden[7] and not tag.left_hidden[7]
    truth = load_truth(path)  # fps from the header line
    assert truth.fps == 10 and truth.blinks == [(0.2, 0.6), (0.7, 0.9)]
    assert load_truth(path, fps=30).blinks[0] == (2 / 30, 6 / 30)


def test_tag_reader_refuses_malformed_lines(tmp_path):
    bad = tmp_path / "bad.tag"
    bad.write_text("#start\n0:-1:X\n#end\n")
    with pytest.raises(DatasetError, match="bad.tag:2: a frame line needs at least 7"):
        read_tag(bad)
    bad.write_text("#start\nzero:-1:X:X:X:X:X\n")
    with pytest.raises(DatasetError, match="must be integers"):
        read_tag(bad)
    bad.write_text("#start\n#end\n")
    with pytest.raises(DatasetError, match="no frame lines"):
        read_tag(bad)


def test_both_matching_rules_on_hand_made_intervals():
    truth = [(0.0, 1.0), (2.0, 2.4), (5.0, 6.0), (8.0, 8.2)]
    pred = [(0.4, 0.6),     # inside the first blink, IoU 0.2: overlap only
            (2.0, 2.3),     # IoU 0.75: both rules
            (2.35, 2.5),    # overlaps the second blink too, but it is taken (one-to-one)
            (5.1, 5.9),     # IoU 0.8
            (9.0, 9.5)]     # no truth near
    assert sorted(match_intervals(truth, pred, "overlap")) == [(0, 0), (1, 1), (2, 3)]
    assert sorted(match_intervals(truth, pred, "iou")) == [(1, 1), (2, 3)]
    ov, io = count_matches(truth, pred, "overlap"), count_matches(truth, pred, "iou")
    assert (ov.tp, ov.fp, ov.fn) == (3, 2, 1)
    assert (io.tp, io.fp, io.fn) == (2, 3, 2)
    assert ov.f1 == pytest.approx(2 * 3 / (2 * 3 + 2 + 1))
    # the maximum matching: a greedy choice of (0, 0) would leave truth 1 unmatched
    assert len(match_intervals([(0, 2), (2, 4)], [(1, 3), (0, 1)], "overlap")) == 2
    # touching intervals do not overlap
    assert match_intervals([(0.0, 1.0)], [(1.0, 2.0)], "overlap") == []


def _frame(i, fps, state, ear, events=()):
    return {"type": "frame", "frame_number": i + 1, "t": i / fps + 0.5, "eye_state": state,
            "ear": ear, "events": list(events)}


def test_figures_of_a_scripted_session():
    fps = 10.0
    closed = np.zeros(100, bool)
    closed[20:23] = True          # a blink
    closed[50:70] = True          # 2 s closed: one EYES_CLOSED onset at 5.0 + 1.6
    truth = Truth(fps, closed, [(1.9, 2.5), (4.9, 7.1)], np.where(closed, 0.05, 0.3),
                  [(8.0, 9.5)])
    # the session's clock is 0.5 s late; predictions on frames 21-22 and 50-69
    pclosed = np.zeros(100, bool)
    pclosed[21:23] = True
    pclosed[50:70] = True
    events = {23: [{"event": "blink", "t": 23 / fps + 0.5, "start": 21 / fps + 0.5}],
              70: [{"event": "long_closure", "t": 70 / fps + 0.5, "start": 50 / fps + 0.5}],
              67: [{"event": "alarm", "alarm": "EYES_CLOSED", "state": "on",
                    "t": 67 / fps + 0.5}],
              90: [{"event": "alarm", "alarm": "EYES_CLOSED", "state": "on",
                    "t": 90 / fps + 0.5}]}
    records = [{"type": "session"}] + [
        _frame(i, fps, "closed" if pclosed[i] else "open", 0.1 if pclosed[i] else 0.3,
               events.get(i, ())) for i in range(100)] + [
        {"type": "summary", "closing_events": [{"event": "yawn", "start": 8.7, "t": 10.4}]}]
    pred = prediction_from_records(records, fps)
    assert pred.closures[0] == pytest.approx((2.1, 2.3))
    out = evaluate(pred, truth, 1.6).to_dict()
    assert out["blink_overlap"]["f1"] == 1.0
    assert out["frame_accuracy"] == pytest.approx(0.99)
    assert out["ear_rmse"] == pytest.approx(np.sqrt((0.05 ** 2 * 22 + 0.2 ** 2 * 0) / 100 +
                                                    0.25 ** 2 * 1 / 100), abs=1e-4)
    assert out["perclos_true"] == pytest.approx(0.23) and out["perclos_pred"] == 0.22
    assert out["perclos_abs_err"] == pytest.approx(0.01)
    assert out["alarms_true"] == 1 and out["alarms_detected"] == 1
    assert out["alarm_delay_s"] == pytest.approx(0.1)
    assert out["false_alarms"] == 1
    assert out["false_alarms_per_hour"] == pytest.approx(360.0)
    assert out["yawn"]["tp"] == 1


def test_eval_cli(tmp_path, capsys):
    tag = tmp_path / "t.tag"
    tag.write_text(TAG)
    jsonl = tmp_path / "p.jsonl"
    recs = [{"type": "session", "source": {"fps": 10}}] + [
        _frame(i, 10.0, "closed" if i in (3, 4) else "open", 0.2,
               [{"event": "blink", "t": 0.5 + 0.5, "start": 0.3 + 0.5}] if i == 5 else [])
        for i in range(10)]
    jsonl.write_text("".join(json.dumps(r) + "\n" for r in recs))
    out = tmp_path / "e.json"
    assert main(["dsm", "eval", str(jsonl), "--truth", str(tag), "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "any overlap" in text and "IoU >= 0.5" in text
    figures = json.loads(out.read_text())
    assert figures["blink_overlap"]["tp"] == 1 and figures["blink_overlap"]["fn"] == 1
    assert figures["frame_accuracy"] == 1.0
    assert main(["dsm", "eval", str(jsonl), "--truth", str(tmp_path / "none.tag")]) == 2
    assert "truth file not found" in capsys.readouterr().err
    other = tmp_path / "t.csv"
    other.write_text("x")
    assert main(["dsm", "eval", str(jsonl), "--truth", str(other)]) == 2
    assert ".tag file or a synthetic clip's .json" in capsys.readouterr().err
    assert main(["dsm", "eval", str(tmp_path / "none.jsonl"), "--truth", str(tag)]) == 2
    assert "session file not found" in capsys.readouterr().err
