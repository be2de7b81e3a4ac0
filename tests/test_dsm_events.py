"""The driver-state machine on scripted signals: event times that do not depend on the frame
rate, alarms exactly at their thresholds, uncertain frames excluded, PERCLOS and its validity,
calibration, yawns, distraction, no face; and the options' validation."""

import pytest

from hwcodesign.dsm.events import DriverStateMachine, Observation
from hwcodesign.dsm.options import DSMOptions
from hwcodesign.errors import ConfigError

OPEN = {"face": True, "ear": 0.32, "mar": 0.1, "yaw": 0.0, "pitch": 0.0}


def script(fps: int, duration: float, segments, base=None):
    """Observations at t = k / fps for k = 0 .. duration * fps; ``segments`` are (start, end,
    values) overriding ``base`` (default: an open-eyed frontal face) for start <= t < end.
    Every change falls on multiples of 0.2 s, frames of 30, 15 and 5 fps alike."""
    frames = []
    for k in range(int(round(duration * fps)) + 1):
        t = k / fps
        values = dict(base or OPEN)
        for start, end, over in segments:
            if start <= t < end:
                values.update(over)
        if not values["face"]:
            values = {"face": False}
        frames.append(Observation(t, **values))
    return frames


def run(frames, **options):
    machine = DriverStateMachine(DSMOptions(**options))
    states = [machine.update(f) for f in frames]
    return machine, states, [e for s in states for e in s.events] + machine.finish()


def key(event):
    return tuple((k, round(v, 9) if isinstance(v, float) else v) for k, v in sorted(event.items()))


CLOSED, TURNED, YAWN = {"ear": 0.1}, {"yaw": 45.0, "ear": 0.1}, {"mar": 0.8}
SCENARIO = [
    (2.0, 2.2, CLOSED),                   # blink 0.2 s
    (3.0, 3.4, CLOSED),                   # blink 0.4 s
    (5.0, 5.8, CLOSED),                   # long closure 0.8 s
    (12.0, 14.0, CLOSED),                 # EYES_CLOSED: 2 s
    (16.0, 18.4, YAWN),                   # a yawn of 2.4 s
    (20.0, 23.0, {"yaw": 40.0}),          # distracted (and uncertain) for 3 s
    (24.0, 25.0, {"yaw": -25.0}),         # looking right, not distracted
    (26.0, 28.0, TURNED),                 # uncertain: not a closure
    (30.0, 32.0, {"face": False}),        # no face for 2 s
    (34.0, 34.4, {"ear": 0.2}),           # closed by EAR, only half by the closure fraction
]


def test_event_times_do_not_depend_on_the_frame_rate():
    """(PERCLOS itself is compared at common times; its DROWSY threshold is crossed between
    frames, so it is left out here: perclos_alarm high.)"""
    results = {}
    for fps in (30, 15, 5):
        machine, states, events = run(script(fps, 40.0, SCENARIO), perclos_window_s=10.0,
                                      perclos_alarm=0.9)
        perclos = {round(s_t, 6): s.perclos for s_t, s in
                   ((f.t, s) for f, s in zip(script(fps, 40.0, SCENARIO), states))
                   if abs(s_t - round(s_t)) < 1e-9}
        results[fps] = ([key(e) for e in events], perclos, machine.summary())
    events30, perclos30, summary30 = results[30]
    for fps in (15, 5):
        events, perclos, summary = results[fps]
        assert events == events30, fps
        assert perclos.keys() == perclos30.keys()
        for t, p in perclos.items():
            for k in ("ear", "p70", "p80"):
                a, b = p[k], perclos30[t][k]
                assert (a is None and b is None) or a == pytest.approx(b, abs=1e-9), (fps, t, k)
            assert p["valid"] == perclos30[t]["valid"]
        for k in ("blinks", "long_closures", "yawns", "alarms"):
            assert summary[k] == summary30[k]
    names = [dict(e)["event"] for e in events30]
    assert names.count("blink") == 3 and names.count("long_closure") == 2
    assert names.count("yawn") == 1
    alarms = [(dict(e)["alarm"], dict(e)["state"], dict(e)["t"]) for e in events30
              if dict(e)["event"] == "alarm"]
    # off once the eyes have stayed open reopen_min_s (0.4 s) after the closure
    assert ("EYES_CLOSED", "on", 13.6) in alarms and ("EYES_CLOSED", "off", 14.4) in alarms
    assert ("DISTRACTED", "on", 22.0) in alarms and ("DISTRACTED", "off", 23.0) in alarms
    assert ("NO_FACE", "on", 31.0) in alarms and ("NO_FACE", "off", 32.0) in alarms
    blinks = [dict(e) for e in events30 if dict(e)["event"] == "blink"]
    assert [(b["start"], b["t"]) for b in blinks] == [(2.0, 2.2), (3.0, 3.4), (34.0, 34.4)]


@pytest.mark.parametrize("fps", [30, 15, 5])
def test_eyes_closed_alarm_fires_exactly_at_its_threshold(fps):
    # closed at every frame of [2.0, 3.6]: 1.6 s from the first closed frame -> alarm at 3.6
    _, states, events = run(script(fps, 6.0, [(2.0, 3.6 + 1e-9, CLOSED)]))
    on = [e for e in events if e.get("alarm") == "EYES_CLOSED" and e["state"] == "on"]
    assert [e["t"] for e in on] == [pytest.approx(3.6, abs=1e-9)]
    # open again at 3.6: 1.6 s minus one frame of closed eyes -> no alarm, a long closure
    _, _, events = run(script(fps, 6.0, [(2.0, 3.6 - 1e-9, CLOSED)]))
    assert not [e for e in events if e.get("alarm") == "EYES_CLOSED"]
    closure = [e for e in events if e["event"] == "long_closure"]
    assert len(closure) == 1 and closure[0]["duration"] == pytest.approx(1.6, abs=1e-9)


@pytest.mark.parametrize("fps", [30, 15, 5])
def test_a_flicker_open_inside_a_closure_does_not_split_it(fps):
    # closed [1.0, 3.0) but open at [1.6, 1.8) and [2.2, 2.4): with reopen_min_s longer than
    # those 0.2 s (0.4), one long closure, and the EYES_CLOSED alarm counts on through the
    # flickers (1.6 s after 1.0), off 0.4 s after the eyes open
    segments = [(1.0, 1.6, CLOSED), (1.8, 2.2, CLOSED), (2.4, 3.0, CLOSED)]
    _, _, events = run(script(fps, 5.0, segments), reopen_min_s=0.4)
    closures = [(e["event"], round(e["start"], 9), round(e["t"], 9)) for e in events
                if e["event"] in ("blink", "long_closure")]
    assert closures == [("long_closure", 1.0, 3.0)]
    alarms = [(e["state"], round(e["t"], 9)) for e in events if e.get("alarm") == "EYES_CLOSED"]
    assert alarms == [("on", 2.6), ("off", 3.4)]
    # open for reopen_min_s or longer: three closures, as with 0 (every open frame ends one)
    for reopen in (0.0, 0.1, 0.2):
        _, _, events = run(script(fps, 5.0, segments), reopen_min_s=reopen)
        got = [(round(e["start"], 9), round(e["t"], 9)) for e in events
               if e["event"] in ("blink", "long_closure")]
        assert got == [(1.0, 1.6), (1.8, 2.2), (2.4, 3.0)], reopen


def test_a_closure_whose_eyes_reopened_just_before_the_end_still_counts():
    # open again at 4.8, the clip ends at 5.0: less than reopen_min_s, yet the eyes were seen
    machine, _, events = run(script(30, 5.0, [(4.5, 4.8, CLOSED)]))
    assert [(e["event"], round(e["start"], 9), round(e["t"], 9)) for e in events
            if e["event"] in ("blink", "long_closure")] == [("blink", 4.5, 4.8)]
    assert machine.summary()["blinks"] == 1
    # still closed at the end: nothing is known about its end, so it is not counted
    _, _, events = run(script(30, 5.0, [(4.5, 5.1, CLOSED)]))
    assert not [e for e in events if e["event"] in ("blink", "long_closure")]


def test_closed_alarm_frames_counts_consecutive_frames_for_parity():
    frames = script(30, 6.0, [(1.0, 4.0, CLOSED)])
    _, states, events = run(frames, closed_alarm_frames=48)
    on = [e for e in events if e.get("alarm") == "EYES_CLOSED" and e["state"] == "on"]
    assert [e["t"] for e in on] == [pytest.approx((30 + 47) / 30)]  # the 48th closed frame
    assert "EYES_CLOSED" not in states[30 + 46].alarms and "EYES_CLOSED" in states[77].alarms
    # the counter is the deliverable's: one open frame starts it again (no flicker rule)
    frames = script(30, 6.0, [(1.0, 2.0, CLOSED), (2.0 + 1 / 30, 4.0, CLOSED)])
    _, states, events = run(frames, closed_alarm_frames=48)
    on = [e for e in events if e.get("alarm") == "EYES_CLOSED" and e["state"] == "on"]
    assert [e["t"] for e in on] == [pytest.approx((61 + 47) / 30)]


def test_uncertain_frames_are_excluded_from_perclos_and_never_closed():
    turned = script(30, 20.0, [(10.0, 15.0, TURNED)])
    _, states, events = run(turned, perclos_window_s=10.0)
    assert {s.eye_state for s in states[300:450]} == {"uncertain"}
    assert not any(s.eyes_closed for s in states)
    assert states[-1].perclos["ear"] == 0.0 and states[-1].perclos["valid"]
    assert not [e for e in events if e["event"] in ("blink", "long_closure")
                or e.get("alarm") == "EYES_CLOSED"]
    frontal = script(30, 20.0, [(10.0, 15.0, CLOSED)])
    _, states, events = run(frontal, perclos_window_s=10.0)
    assert states[-1].perclos["ear"] == pytest.approx(0.5, abs=1e-9)
    assert [e["alarm"] for e in events if e["event"] == "alarm" and e["state"] == "on"] \
        == ["DROWSY", "EYES_CLOSED"]  # DROWSY just after 11.5 s, EYES_CLOSED at 11.6 s
    # a closure interrupted by a turned head is not a blink: nothing is known meanwhile
    _, _, events = run(script(30, 5.0, [(1.0, 1.2, CLOSED), (1.2, 1.4, TURNED)]))
    assert not [e for e in events if e["event"] in ("blink", "long_closure")]


def test_perclos_is_not_valid_until_its_window_has_filled():
    _, states, _ = run(script(10, 12.0, [(1.0, 2.0, CLOSED)]), perclos_window_s=10.0)
    assert states[0].perclos == {"ear": None, "p70": None, "p80": None, "valid": False}
    assert not states[99].perclos["valid"] and states[100].perclos["valid"]
    assert states[100].perclos["ear"] == pytest.approx(0.1)
    assert states[99].blink_rate_per_min is None
    assert states[100].blink_rate_per_min is None or states[100].blink_rate_per_min >= 0
    # 11.0 s: the window [1.0, 11.0] still holds the closure, at 12.0 it has slid past it
    assert states[110].perclos["ear"] == pytest.approx(0.1)
    assert states[120].perclos["ear"] == 0.0


@pytest.mark.parametrize("fps", [30, 5])
def test_drowsy_alarm_follows_perclos_within_one_frame(fps):
    """PERCLOS passes perclos_alarm between frames: DROWSY is on at the first frame past it."""
    _, states, events = run(script(fps, 25.0, [(10.0, 25.1, CLOSED)]), perclos_window_s=10.0,
                            perclos_alarm=0.3, closed_alarm_s=100.0)
    on = [e["t"] for e in events if e.get("alarm") == "DROWSY" and e["state"] == "on"]
    assert len(on) == 1 and 13.0 < on[0] <= 13.0 + 1.0 / fps + 1e-9  # 3 s of 10 closed
    assert all(s.perclos["ear"] <= 0.3 + 1e-9 for s in states if "DROWSY" not in s.alarms
               and s.perclos["ear"] is not None)


def test_calibration_and_the_closure_fraction_forms_of_perclos():
    # 10 s of open eyes calibrate 0.32; then 5 s at EAR 0.2 (closure 0.54) and 5 s at 0.1 (0.98)
    frames = script(30, 20.0, [(10.0, 15.0, {"ear": 0.2}), (15.0, 20.0 + 1e-9, CLOSED)])
    machine, states, events = run(frames, perclos_window_s=10.0, closed_alarm_s=100.0)
    calibrated = [e for e in events if e["event"] == "calibrated"]
    assert len(calibrated) == 1 and calibrated[0]["t"] == pytest.approx(10.0)
    assert calibrated[0]["open_ear"] == pytest.approx(0.32)
    assert states[299].closure is None and states[300].closure == pytest.approx(
        (0.32 - 0.2) / (0.32 * 0.7))
    p = states[-1].perclos
    assert p["ear"] == pytest.approx(1.0) and p["p80"] == pytest.approx(0.5, abs=1e-9) \
        and p["p70"] == pytest.approx(0.5, abs=1e-9)
    assert machine.summary()["calibration"]["open_ear"] == pytest.approx(0.32)


def test_rolling_baseline_follows_the_driver():
    frames = script(10, 30.0, [(10.0, 30.1, {"ear": 0.27})])
    _, states, events = run(frames, baseline="rolling", calibrate_s=5.0)
    assert [e["t"] for e in events if e["event"] == "calibrated"] == [pytest.approx(5.0)]
    assert states[90].closure == 0.0  # baseline 0.32: 0.27 is open ... ish
    assert states[200].closure == pytest.approx(0.0)  # baseline now 0.27


def test_yawns_hysteresis_duration_and_the_break_suggestion():
    # MAR 0.8 then 0.5 (between close 0.45 and open 0.6: still open) for 2 s in all -> a yawn
    _, states, events = run(script(10, 8.0, [(1.0, 2.0, YAWN), (2.0, 3.0, {"mar": 0.5})]))
    yawns = [e for e in events if e["event"] == "yawn"]
    assert len(yawns) == 1 and yawns[0]["start"] == 1.0 and yawns[0]["t"] == pytest.approx(3.0)
    assert not states[24].yawning and states[25].yawning and not states[30].yawning
    # too short: 1 s open
    _, _, events = run(script(10, 5.0, [(1.0, 2.0, YAWN)]))
    assert not [e for e in events if e["event"] == "yawn"]
    # three yawns within 10 minutes suggest a break, for break_alarm_s
    segments = [(10.0 * i, 10.0 * i + 2.0, YAWN) for i in (1, 2, 3)]
    _, _, events = run(script(10, 60.0, segments), break_alarm_s=5.0)
    on = [e for e in events if e.get("alarm") == "BREAK_SUGGESTED"]
    assert [(e["state"], e["t"]) for e in on] == [("on", pytest.approx(31.5)),
                                                  ("off", pytest.approx(36.5))]


def test_head_flags_distraction_and_no_face():
    frames = script(10, 12.0, [(1.0, 2.0, {"yaw": 25.0}), (3.0, 6.0, {"pitch": -30.0}),
                               (7.0, 9.5, {"face": False})])
    _, states, events = run(frames)
    assert states[15].looking_left and not states[15].looking_right
    assert not states[15].distracted  # 25 deg: looking, not beyond the distraction limit
    assert not states[49].distracted and states[50].distracted  # 2 s of pitch -30
    alarms = [(e["alarm"], e["state"], e["t"]) for e in events if e["event"] == "alarm"]
    assert alarms == [("DISTRACTED", "on", pytest.approx(5.0)),
                      ("DISTRACTED", "off", pytest.approx(6.0)),
                      ("NO_FACE", "on", pytest.approx(8.0)),
                      ("NO_FACE", "off", pytest.approx(9.5))]
    assert states[75].eye_state == "none" and not states[75].alert and states[85].alert


def test_timestamps_that_go_back_are_held():
    machine = DriverStateMachine()
    machine.update(Observation(1.0, **OPEN))
    machine.update(Observation(0.5, **OPEN))
    assert machine.last_t == 1.0


@pytest.mark.parametrize("field,value,message", [
    ("ear_closed", -0.1, "ear_closed must be"),
    ("closed_alarm_s", 0, "closed_alarm_s must be"),
    ("closed_alarm_frames", 0, "closed_alarm_frames must be"),
    ("baseline", "median", "baseline must be one of"),
    ("detect_every", 2.5, "detect_every must be"),
    ("look_yaw_deg", 120, "look_yaw_deg must be"),
])
def test_options_are_validated(field, value, message):
    with pytest.raises(ConfigError, match=message):
        DSMOptions(**{field: value})


def test_options_rules_and_mappings():
    with pytest.raises(ConfigError, match="yawn_mar_close"):
        DSMOptions(yawn_mar_open=0.4, yawn_mar_close=0.5)
    with pytest.raises(ConfigError, match="unknown field 'ear_close'"):
        DSMOptions.from_mapping({"ear_close": 0.2})
    assert DSMOptions.from_mapping({"detect_every": 2}).detect_every == 2
    assert DSMOptions().closed_alarm_s == pytest.approx(48 / 30)
