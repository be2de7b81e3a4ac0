"""The declarative config base: every constraint kind, the one type rule, the one wording of
messages, mappings and YAML, cross-field rules, and the option classes built on it."""

from __future__ import annotations

import math
from dataclasses import FrozenInstanceError, dataclass, fields

import numpy as np
import pytest

from hwcodesign.config import (
    KERNEL_CLOCK_MHZ,
    AnyOf,
    Boolean,
    Choice,
    Config,
    Fields,
    Integer,
    Nullable,
    Pair,
    Real,
    String,
    Tuple,
    check_value,
    validate_fields,
)
from hwcodesign.errors import ConfigError


def refused(constraint, value, description: str) -> None:
    """``value`` is refused with the unified message naming ``description``."""
    with pytest.raises(ConfigError) as err:
        check_value("thing", "f", value, constraint)
    assert str(err.value) == f"thing: f must be {description}, got {value!r}"


# ------------------------------------------------------------------------------ integers
@pytest.mark.parametrize("closed, low_ok, high_ok, text", [
    ("both", True, True, "an integer in [1, 5]"),
    ("left", True, False, "an integer in [1, 5)"),
    ("right", False, True, "an integer in (1, 5]"),
    ("neither", False, False, "an integer in (1, 5)"),
])
def test_integer_ends_open_or_closed(closed, low_ok, high_ok, text):
    c = Integer(1, 5, closed=closed)
    assert c.description == text
    assert c.accepts(1) is low_ok and c.accepts(5) is high_ok
    assert c.accepts(3) and not c.accepts(0) and not c.accepts(6)


def test_integer_half_bounded_and_unbounded_descriptions():
    assert Integer(1, None).description == "an integer >= 1"
    assert Integer(0, None, closed="neither").description == "an integer > 0"
    assert Integer(None, 7).description == "an integer <= 7"
    assert Integer(None, 7, closed="left").description == "an integer < 7"
    assert Integer().description == "an integer"
    assert Integer(1, None).accepts(10**30) and not Integer(None, 7, closed="left").accepts(7)
    with pytest.raises(ValueError):
        Integer(1, 2, closed="open")


def test_integer_type_rule():
    c = Integer(0, 100)
    for v in (np.int8(3), np.int64(3), np.uint16(3)):
        stored = check_value("thing", "f", v, c)
        assert stored == 3 and type(stored) is int
    for bad in (4.0, np.float64(4.0), True, np.bool_(True), "4", None, [4], 4.5):
        refused(c, bad, "an integer in [0, 100]")


# ------------------------------------------------------------------------------ numbers
def test_real_accepts_ints_and_numpy_numbers_not_bool():
    c = Real(0, 1, closed="right")
    assert c.description == "a number in (0, 1]"
    assert check_value("thing", "f", 1, c) == 1 and type(check_value("thing", "f", 1, c)) is int
    stored = check_value("thing", "f", np.float32(0.5), c)
    assert stored == 0.5 and type(stored) is float
    assert check_value("thing", "f", np.int64(1), c) == 1
    for bad in (0, 0.0, 1.5, True, False, "0.5", None):
        refused(c, bad, "a number in (0, 1]")
    assert type(check_value("thing", "f", 1, Real(0, 1, as_float=True))) is float


def test_real_refuses_nan_and_inf_unless_allowed():
    for bounded in (Real(), Real(0, None), Real(None, 5)):
        assert not bounded.accepts(float("nan"))
        assert not bounded.accepts(float("inf")) and not bounded.accepts(np.float64("-inf"))
    assert Real(finite=False).accepts(float("inf")) and Real(finite=False).accepts(math.nan)
    assert Real(0, None, finite=False).accepts(float("inf"))
    assert not Real(0, None, finite=False).accepts(float("nan"))  # NaN lies in no range
    refused(Real(0, 1), float("nan"), "a number in [0, 1]")


# ------------------------------------------------------------------------------ the others
def test_choice_follows_the_type_rule():
    c = Choice((1, 2))
    assert c.description == "one of 1, 2"
    assert check_value("thing", "f", np.int64(2), c) == 2
    for bad in (True, 1.0, "1", 3, None, np.array([1, 2])):
        assert not c.accepts(bad), bad
    s = Choice(("wrap", "saturate"))
    assert s.accepts("wrap") and not s.accepts("WRAP") and not s.accepts(["wrap"])
    refused(s, "clip", "one of wrap, saturate")
    assert Choice((True,)).accepts(True) and not Choice((True,)).accepts(1)


def test_boolean_string_nullable_anyof():
    assert Boolean().accepts(True) and Boolean().accepts(np.bool_(False))
    refused(Boolean(), 1, "true or false")
    refused(Boolean(), "yes", "true or false")
    assert String().accepts("") and not String(nonempty=True).accepts("  ")
    word = String(r"[a-z]+\d?")
    assert word.accepts("ab1") and not word.accepts("ab12") and not word.accepts(3)
    assert word.description == r"a string matching [a-z]+\d?"
    refused(String(r"\S+", description="one word"), "two words", "one word")
    n = Nullable(Integer(1, None))
    assert n.description == "an integer >= 1 or null"
    assert check_value("thing", "f", None, n) is None and n.accepts(3) and not n.accepts(0)
    either = AnyOf(Integer(), String())
    assert either.description == "an integer or a string"
    assert either.accepts(-3) and either.accepts("seed") and not either.accepts(1.5)
    assert not either.accepts(True)


def test_pairs_and_tuples():
    p = Pair(Real(0, 10, closed="right", as_float=True), ordered=True)
    assert p.description == "a (low, high) pair with low <= high, each a number in (0, 10]"
    assert check_value("thing", "f", [1, 2], p) == (1.0, 2.0)
    assert check_value("thing", "f", np.array([0.5, 0.5]), p) == (0.5, 0.5)
    for bad in ((2, 1), (0, 1), 1.0, (1, 2, 3), "12", {"a": 1, "b": 2}, (1, float("nan"))):
        assert not p.accepts(bad), bad
    t = Tuple(Integer(0, None), String())
    assert check_value("thing", "f", (np.int32(3), "x"), t) == (3, "x")
    assert not t.accepts(("x", 3)) and not t.accepts((3,))


def test_nested_fields_name_the_nested_field():
    schema = {"docs": Fields({"a": String(nonempty=True), "b": String(nonempty=True)},
                             required=("a", "b"), description="a mapping of figure: document")}
    assert validate_fields("f.yaml", {"docs": {"a": "x", "b": "y"}}, schema) == {
        "docs": {"a": "x", "b": "y"}}
    for docs, message in [({"a": "x"}, "f.yaml: docs: missing field 'b' (a non-empty string)"),
                          ({"a": "x", "b": "y", "c": "z"},
                           "f.yaml: docs: unknown field 'c'; known fields: a, b"),
                          ({"a": "x", "b": ""},
                           "f.yaml: docs: b must be a non-empty string, got ''"),
                          ("x", "f.yaml: docs must be a mapping of figure: document, got 'x'")]:
        with pytest.raises(ConfigError) as err:
            validate_fields("f.yaml", {"docs": docs}, schema)
        assert str(err.value) == message


# ------------------------------------------------------------------------------ the base
@dataclass(frozen=True)
class _Demo(Config):
    lanes: int = 2
    clock_mhz: float | None = None
    mode: str = "fast"
    window: tuple[int, int] = (0, 4)
    lambda_: float = 0.5

    WHAT = "demo"
    ALIASES = {"lambda_": "lambda"}
    CONSTRAINTS = {"lanes": Integer(1, 8), "clock_mhz": Nullable(KERNEL_CLOCK_MHZ),
                   "mode": Choice(("fast", "small")), "window": Pair(Integer(0, None)),
                   "lambda_": Real(0, None, closed="neither", as_float=True)}

    def check_rules(self) -> None:
        self.require(self.window[1] - self.window[0] >= self.lanes,
                     f"window ({self.window}) must hold at least lanes ({self.lanes}) values")


def test_fields_are_checked_and_stored_at_construction():
    d = _Demo(lanes=np.int64(3), window=[1, 5], lambda_=1)
    assert (type(d.lanes), d.window, type(d.lambda_)) == (int, (1, 5), float)
    with pytest.raises(FrozenInstanceError):
        d.lanes = 4
    for kw, message in [(dict(lanes=4.0), "demo: lanes must be an integer in [1, 8], got 4.0"),
                        (dict(lanes=True), "demo: lanes must be an integer in [1, 8], got True"),
                        (dict(clock_mhz=1000.5), "demo: clock_mhz must be a number in "
                                                 "(0, 1000] (MHz) or null, got 1000.5"),
                        (dict(lambda_=0), "demo: lambda must be a number > 0, got 0")]:
        with pytest.raises(ConfigError) as err:
            _Demo(**kw)
        assert str(err.value) == message


def test_cross_field_rule_runs_after_the_field_checks():
    with pytest.raises(ConfigError) as err:
        _Demo(lanes=5)
    assert str(err.value) == "demo: window ((0, 4)) must hold at least lanes (5) values"
    with pytest.raises(ConfigError, match="lanes must be an integer"):  # field check first
        _Demo(lanes="5")


def test_from_mapping_messages():
    assert _Demo.from_mapping(None) == _Demo() and _Demo.from_mapping({"lambda": 2}).lambda_ == 2
    d = _Demo()
    assert _Demo.from_mapping(d) is d
    cases = [({"lane": 1}, None,
              "demo: unknown field 'lane'; known fields: lanes, clock_mhz, mode, window, lambda"),
             ({"lambda_": 1}, "d.yaml", "d.yaml: unknown field 'lambda_'; known fields: "
                                        "lanes, clock_mhz, mode, window, lambda"),
             ([1, 2], "d.yaml", "d.yaml: expected a mapping of field: value, got a list"),
             ({"mode": "slow"}, "d.yaml",
              "d.yaml: demo: mode must be one of fast, small, got 'slow'"),
             ({"mode": "slow"}, None, "demo: mode must be one of fast, small, got 'slow'")]
    for values, source, message in cases:
        with pytest.raises(ConfigError) as err:
            _Demo.from_mapping(values, source)
        assert str(err.value) == message


def test_yaml_round_trip(tmp_path):
    d = _Demo(lanes=3, clock_mhz=250, mode="small", window=(2, 9), lambda_=0.25)
    assert d.to_dict() == {"lanes": 3, "clock_mhz": 250, "mode": "small", "window": (2, 9),
                           "lambda": 0.25}
    path = tmp_path / "sub" / "d.yaml"
    d.save(path)
    assert "lambda: 0.25" in path.read_text() and not list(path.parent.glob(".*.tmp"))
    assert _Demo.load(path) == d
    path.write_text("lanes: 9\n")
    with pytest.raises(ConfigError, match=r"d\.yaml: demo: lanes must be an integer in \[1, 8\]"):
        _Demo.load(path)
    path.write_text("lanes: [3\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        _Demo.load(path)


# ------------------------------------------------------------------------------ its users
def _option_classes():
    from hwcodesign.cost import HLSDesign, Widths
    from hwcodesign.ert.distill import Augmentation
    from hwcodesign.ert.trainer import TrainOptions
    from hwcodesign.quantize import ConvQuantSpec, QuantSpec
    from hwcodesign.quantize.leaf_codebooks import LeafCodebookSpec

    return [QuantSpec, ConvQuantSpec, LeafCodebookSpec, TrainOptions, Widths, HLSDesign,
            Augmentation]


@pytest.mark.parametrize("cls", _option_classes(), ids=lambda c: c.__name__)
def test_every_option_class_constrains_every_field_and_round_trips(cls, tmp_path):
    assert issubclass(cls, Config)
    assert set(cls.CONSTRAINTS) == {f.name for f in fields(cls)}
    default = cls()
    assert cls.from_mapping(default.to_dict()) == default
    default.save(tmp_path / "o.yaml")
    assert cls.load(tmp_path / "o.yaml") == default
    with pytest.raises(ConfigError, match=r"unknown field 'bogus'; known fields: "):
        cls.from_mapping({"bogus": 1})


def test_one_kernel_clock_range_for_the_estimator_and_the_project_writer():
    from hwcodesign.cost import HLSDesign
    from hwcodesign.emit.hls_project import check_project_args

    for ok in (1000, 0.5, np.float32(250)):
        HLSDesign(clock_mhz=ok)
        check_project_args("xczu7ev-ffvc1156-2-e", ok, None)
    for bad in (1000.5, 2000, 0, -1, float("nan"), True, "300"):
        with pytest.raises(ConfigError, match=r"clock_mhz must be a number in \(0, 1000\]"):
            HLSDesign(clock_mhz=bad)
        with pytest.raises(ConfigError, match=r"clock_mhz must be a number in \(0, 1000\]"):
            check_project_args("xczu7ev-ffvc1156-2-e", bad, None)
