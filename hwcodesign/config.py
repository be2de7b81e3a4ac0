"""Declarative validation of every options object: constraint objects, one type rule, one
wording for every message, and a dataclass base that checks its fields when it is built.

A validated dataclass subclasses :class:`Config` and states, in the spirit of scikit-learn's
``_parameter_constraints``, what each field must be::

    @dataclass(frozen=True)
    class Design(Config):
        lanes: int = 1
        clock_mhz: float | None = None

        WHAT = "design"
        CONSTRAINTS = {"lanes": Integer(1, None), "clock_mhz": Nullable(KERNEL_CLOCK_MHZ)}

        def check_rules(self):             # cross-field rules, after the field checks
            self.require(self.lanes <= 64, "lanes must be at most 64")

The checks run at construction (``__post_init__``), so an invalid object never exists.

The type rule, the same for every field: Python and numpy integers are integers, ``bool`` is
never an integer (nor a number), a float is never an integer even when its value is integral
(``4.0`` is refused); numbers (:class:`Real`) accept ints and numpy numbers but not bool, and
NaN or infinity only where a field allows them.

The wording, the same for every message (all raised as :class:`~hwcodesign.errors.ConfigError`)::

    <what>: <field> must be <description>, got <value!r>
    <what>: unknown field 'x'; known fields: a, b, c
    <what>: missing field 'x' (<description>)
    <source>: expected a mapping of field: value, got <kind>
"""

from __future__ import annotations

import math
import numbers
import os
import re
import reprlib
from collections.abc import Iterable, Mapping
from dataclasses import fields
from typing import Any, ClassVar

import numpy as np

from ._io import atomic_write_text, read_yaml
from .errors import ConfigError

__all__ = [
    "KERNEL_CLOCK_MHZ",
    "AnyOf",
    "Boolean",
    "Choice",
    "Config",
    "Constraint",
    "Fields",
    "Integer",
    "Nullable",
    "Pair",
    "Real",
    "Refused",
    "String",
    "Tuple",
    "check_known",
    "check_value",
    "expect_mapping",
    "is_integer",
    "is_real",
    "missing_field",
    "unknown_field",
    "validate_fields",
]


# ------------------------------------------------------------------------------ the type rule
def is_bool(value) -> bool:
    """True for Python and numpy booleans."""
    return isinstance(value, (bool, np.bool_))


def is_integer(value) -> bool:
    """True for Python and numpy integers; False for bool and for every float (even ``4.0``)."""
    return isinstance(value, (numbers.Integral, np.integer)) and not is_bool(value)


def is_real(value) -> bool:
    """True for Python and numpy ints and floats (NaN and inf included); False for bool."""
    return isinstance(value, (numbers.Real, np.integer, np.floating)) and not is_bool(value)


def _plain(value):
    """A numpy scalar as the Python number it holds; anything else as it is."""
    return value.item() if isinstance(value, np.generic) else value


# ------------------------------------------------------------------------------ constraints
class Refused(Exception):
    """Raised by :meth:`Constraint.coerce` for a value the constraint does not allow."""


class Constraint:
    """What one value must be.

    ``description`` completes the sentence "<field> must be ..."; :meth:`coerce` returns the
    value to store (e.g. a numpy integer as ``int``) or raises :class:`Refused`.
    """

    description = "a valid value"

    def coerce(self, value):
        """The value to store for an allowed ``value``; :class:`Refused` otherwise."""
        raise NotImplementedError

    def accepts(self, value) -> bool:
        """Whether ``value`` is allowed."""
        try:
            self.coerce(value)
        except Refused:
            return False
        return True

    def check(self, what: str, name: str, value):
        """The stored value of ``value``, or ConfigError ``"<what>: <name> must be <description>,
        got <value!r>"``."""
        try:
            return self.coerce(value)
        except Refused:
            raise ConfigError(f"{what}: {name} must be {self.description}, got "
                              f"{_shown(value)}") from None

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.description!r})"


def _shown(value, limit: int = 200) -> str:
    """``repr(value)``, cut to ``limit`` characters: a message must stay one short line even
    for a value of megabytes."""
    short = reprlib.Repr()
    short.maxstring = short.maxother = short.maxlong = limit
    short.maxlist = short.maxtuple = short.maxdict = short.maxset = 20
    text = short.repr(value)
    return text if len(text) <= limit else text[:limit] + "..."


_CLOSED = ("both", "left", "right", "neither")


class _Range(Constraint):
    """A value of some kind between ``low`` and ``high`` (None: unbounded on that side);
    ``closed`` says which finite ends are allowed: both, left, right or neither."""

    kind = "a value"

    def __init__(self, low=None, high=None, closed: str = "both",
                 description: str | None = None):
        if closed not in _CLOSED:
            raise ValueError(f"closed must be one of {', '.join(_CLOSED)}, got {closed!r}")
        self.low, self.high, self.closed = low, high, closed
        self.description = description or self._describe()

    @property
    def _low_closed(self) -> bool:
        return self.closed in ("both", "left")

    @property
    def _high_closed(self) -> bool:
        return self.closed in ("both", "right")

    def _describe(self) -> str:
        lo, hi = self.low, self.high
        if lo is None and hi is None:
            return self.kind
        if hi is None:
            return f"{self.kind} {'>=' if self._low_closed else '>'} {lo}"
        if lo is None:
            return f"{self.kind} {'<=' if self._high_closed else '<'} {hi}"
        return (f"{self.kind} in {'[' if self._low_closed else '('}{lo}, "
                f"{hi}{']' if self._high_closed else ')'}")

    def in_range(self, value) -> bool:
        """Whether ``value`` (a number) lies between the ends."""
        if self.low is not None and not (value >= self.low if self._low_closed
                                         else value > self.low):
            return False
        return self.high is None or bool(value <= self.high if self._high_closed
                                         else value < self.high)


class Integer(_Range):
    """A Python or numpy integer in a range, stored as ``int``; never bool or a float.

    ``Integer(1, None)`` is "an integer >= 1", ``Integer(0, 2**31, closed="left")`` one in
    [0, 2^31).
    """

    kind = "an integer"

    def coerce(self, value):
        if not is_integer(value) or not self.in_range(value):
            raise Refused
        return int(value)


class Real(_Range):
    """A number (int, float or numpy number; never bool) in a range.

    NaN and infinity are refused unless ``finite=False``.  Python numbers are stored as given
    (an int stays an int), numpy numbers as the Python number they hold, and every value as a
    float with ``as_float=True``.
    """

    kind = "a number"

    def __init__(self, low=None, high=None, closed: str = "both", *, finite: bool = True,
                 as_float: bool = False, description: str | None = None):
        super().__init__(low, high, closed, description)
        self.finite, self.as_float = finite, as_float

    def coerce(self, value):
        if not is_real(value):
            raise Refused
        v = float(value)
        if (self.finite and not math.isfinite(v)) or not self.in_range(v):  # NaN is in no range
            raise Refused
        return v if self.as_float else _plain(value)


class Choice(Constraint):
    """One of ``options``, compared by the type rule (``True`` is not ``1``, ``128.0`` is not
    ``128``, ``"1"`` is not ``1``); stored as the matching option."""

    def __init__(self, options: Iterable, description: str | None = None):
        self.options = tuple(options)
        self.description = description or "one of " + ", ".join(map(str, self.options))

    def coerce(self, value):
        for option in self.options:
            if is_bool(option) != is_bool(value) or isinstance(option, str) != isinstance(
                    value, str) or (is_integer(option) and not is_integer(value)):
                continue
            try:
                equal = value == option
            except Exception:  # an exotic __eq__ that raises is simply no match
                continue
            if isinstance(equal, (bool, np.bool_)) and equal:
                return option
        raise Refused


class Boolean(Constraint):
    """``True`` or ``False`` (numpy booleans too), stored as ``bool``; never 0/1 or a string."""

    def __init__(self, description: str = "true or false"):
        self.description = description

    def coerce(self, value):
        if not is_bool(value):
            raise Refused
        return bool(value)


class String(Constraint):
    """A ``str``; with ``pattern``, one that the regular expression matches in full; with
    ``nonempty``, one with a character other than white space."""

    def __init__(self, pattern: str | None = None, *, nonempty: bool = False,
                 description: str | None = None):
        self.pattern = None if pattern is None else re.compile(pattern)
        self.nonempty = nonempty
        if description is None:
            description = "a non-empty string" if nonempty else "a string"
            if pattern is not None:
                description += f" matching {pattern}"
        self.description = description

    def coerce(self, value):
        if not isinstance(value, str) or (self.nonempty and not value.strip()) or (
                self.pattern is not None and not self.pattern.fullmatch(value)):
            raise Refused
        return value


class Nullable(Constraint):
    """None, or a value ``inner`` allows."""

    def __init__(self, inner: Constraint, description: str | None = None):
        self.inner = inner
        self.description = description or f"{inner.description} or null"

    def coerce(self, value):
        return None if value is None else self.inner.coerce(value)


class AnyOf(Constraint):
    """A value that one of ``alternatives`` allows (the first that does stores it)."""

    def __init__(self, *alternatives: Constraint, description: str | None = None):
        self.alternatives = alternatives
        self.description = description or " or ".join(a.description for a in alternatives)

    def coerce(self, value):
        for alternative in self.alternatives:
            try:
                return alternative.coerce(value)
            except Refused:
                continue
        raise Refused


class Tuple(Constraint):
    """A sequence (list, tuple, array; not a string or mapping) of exactly one value per item
    constraint, each allowed by its constraint; stored as a tuple.  With ``ordered`` the values
    must not decrease."""

    def __init__(self, *items: Constraint, ordered: bool = False,
                 description: str | None = None):
        self.items, self.ordered = items, ordered
        if description is None:
            description = (f"a sequence of {len(items)} values ("
                           + "; ".join(i.description for i in items) + ")")
            if ordered:
                description += " that do not decrease"
        self.description = description

    def coerce(self, value):
        if isinstance(value, (str, bytes, Mapping)):
            raise Refused
        try:
            values = tuple(value)
        except TypeError:
            raise Refused from None
        if len(values) != len(self.items):
            raise Refused
        out = tuple(item.coerce(v) for item, v in zip(self.items, values))
        if self.ordered and any(b < a for a, b in zip(out, out[1:])):
            raise Refused
        return out


class Pair(Tuple):
    """A ``(low, high)`` pair of values ``item`` allows; with ``ordered``, ``low <= high``."""

    def __init__(self, item: Constraint, *, ordered: bool = False,
                 description: str | None = None):
        if description is None:
            order = " with low <= high" if ordered else ""
            description = f"a (low, high) pair{order}, each {item.description}"
        super().__init__(item, item, ordered=ordered, description=description)


class Fields(Constraint):
    """A nested mapping, checked field by field by :func:`validate_fields` (its messages name
    the nested field, e.g. ``"<what>: sources: luts must be ..."``)."""

    def __init__(self, constraints: Mapping[str, Constraint], required: Iterable[str] = (),
                 description: str = "a mapping of field: value"):
        self.constraints, self.required = dict(constraints), tuple(required)
        self.description = description

    def coerce(self, value):
        if not isinstance(value, Mapping):
            raise Refused
        return validate_fields("value", value, self.constraints, self.required)

    def check(self, what: str, name: str, value):
        if not isinstance(value, Mapping):
            return super().check(what, name, value)
        return validate_fields(f"{what}: {name}", value, self.constraints, self.required)


#: The kernel clock every HLS design and every HLS project takes.  (0, 1000] MHz: the programmable
#: logic of the parts we target (Zynq UltraScale+, Alveo, Versal) does not close timing at or
#: above 1 GHz (its DSP and block RAM limits are below that), so a larger value is a unit
#: mistake, not a design; and the estimator and the project writer must accept the same clocks,
#: so that every design the estimator prices is one the emitter builds.
KERNEL_CLOCK_MHZ = Real(0, 1000, closed="right", description="a number in (0, 1000] (MHz)")


# ------------------------------------------------------------------------------ mappings
def check_value(what: str, name: str, value, constraint: Constraint):
    """``value`` as ``constraint`` stores it, or ConfigError ``"<what>: <name> must be
    <description>, got <value!r>"``."""
    return constraint.check(what, name, value)


def _kind_of(value) -> str:
    return "nothing" if value is None else f"a {type(value).__name__}"


def expect_mapping(source: str, values) -> Mapping:
    """``values`` if it is a mapping, else ConfigError ``"<source>: expected a mapping of
    field: value, got ..."``."""
    if not isinstance(values, Mapping):
        raise ConfigError(f"{source}: expected a mapping of field: value, got "
                          f"{_kind_of(values)}")
    return values


def unknown_field(what: str, name, known: Iterable[str]) -> ConfigError:
    """The error ``"<what>: unknown field 'x'; known fields: a, b, c"`` (to raise)."""
    return ConfigError(f"{what}: unknown field {name!r}; known fields: " + ", ".join(known))


def missing_field(what: str, name: str, constraint: Constraint | None = None) -> ConfigError:
    """The error ``"<what>: missing field 'x' (<description>)"`` (to raise)."""
    detail = f" ({constraint.description})" if constraint is not None else ""
    return ConfigError(f"{what}: missing field {name!r}{detail}")


def check_known(what: str, keys: Iterable, known: Iterable[str]) -> None:
    """ConfigError naming the first of ``keys`` that is not in ``known``, with the known ones."""
    known = list(known)
    for key in keys:
        if key not in known:
            raise unknown_field(what, key, known)


def validate_fields(what: str, values, constraints: Mapping[str, Constraint],
                    required: Iterable[str] = ()) -> dict:
    """Check a mapping against ``constraints`` (one per allowed key): a mapping, no unknown
    key, every ``required`` key present, every value allowed.  Returns the stored values of
    the keys present, in the order of ``constraints``."""
    expect_mapping(what, values)
    check_known(what, values, constraints)
    for name in required:
        if name not in values:
            raise missing_field(what, name, constraints[name])
    return {name: check_value(what, name, values[name], c)
            for name, c in constraints.items() if name in values}


# ------------------------------------------------------------------------------ the base
class Config:
    """Base of a dataclass (frozen or not) whose fields are checked when it is built.

    Subclasses set ``WHAT`` (the object's name in messages), ``CONSTRAINTS`` (field name ->
    :class:`Constraint`, every field) and optionally ``ALIASES`` (field name -> the name used
    in files and messages, e.g. ``lambda_ -> lambda``), and override :meth:`check_rules` for
    rules between fields.  Each field is replaced by the value its constraint stores (numpy
    integers become ``int``).  Do not override ``__post_init__``.
    """

    WHAT: ClassVar[str] = "options"
    CONSTRAINTS: ClassVar[dict[str, Constraint]] = {}
    ALIASES: ClassVar[dict[str, str]] = {}

    def __post_init__(self) -> None:
        for f in fields(self):
            constraint = self.CONSTRAINTS.get(f.name)
            if constraint is not None:
                value = check_value(self.WHAT, self.public_name(f.name), getattr(self, f.name),
                                    constraint)
                object.__setattr__(self, f.name, value)
        self.check_rules()

    def check_rules(self) -> None:
        """Rules between fields, run after every field passed its own check; raise with
        :meth:`require`.  None by default."""

    def require(self, condition: bool, message: str) -> None:
        """ConfigError ``"<what>: <message>"`` unless ``condition`` holds."""
        if not condition:
            raise ConfigError(f"{self.WHAT}: {message}")

    # -- names ------------------------------------------------------------------------
    @classmethod
    def public_name(cls, field_name: str) -> str:
        """The name of a field in files and messages."""
        return cls.ALIASES.get(field_name, field_name)

    @classmethod
    def field_names(cls) -> list[str]:
        """Every field's public name, in declaration order."""
        return [cls.public_name(f.name) for f in fields(cls)]

    @classmethod
    def _field_name(cls, public: str) -> str:
        for name, alias in cls.ALIASES.items():
            if alias == public:
                return name
        return public

    @classmethod
    def constraint(cls, public: str) -> Constraint:
        """The constraint of the field named ``public`` (KeyError for no such field)."""
        return cls.CONSTRAINTS[cls._field_name(public)]

    # -- data in and out --------------------------------------------------------------
    @classmethod
    def from_mapping(cls, values, source: str | None = None):
        """From a mapping of public field names (e.g. parsed YAML); an instance is returned
        as it is and None gives the defaults.  ``source`` (a file name, say) prefixes every
        message; a non-mapping or an unknown field is refused with the known fields."""
        if isinstance(values, cls):
            return values
        label = source or cls.WHAT
        values = expect_mapping(label, {} if values is None else values)
        known = cls.field_names()
        check_known(label, values, known)
        try:
            return cls(**{cls._field_name(k): v for k, v in values.items()})
        except ConfigError as exc:
            if source is None or source == cls.WHAT:
                raise
            raise ConfigError(f"{source}: {exc}") from None

    @classmethod
    def load(cls, path: str | os.PathLike):
        """Read from a YAML file (``yaml.safe_load``); messages name the file."""
        return cls.from_mapping(read_yaml(path, cls.WHAT), str(path))

    def to_dict(self) -> dict[str, Any]:
        """The fields as plain data, by public name, in declaration order."""
        return {self.public_name(f.name): getattr(self, f.name) for f in fields(self)}

    def save(self, path: str | os.PathLike) -> None:
        """Write :meth:`to_dict` as YAML, atomically (:meth:`load` reads it back)."""
        import yaml

        atomic_write_text(path, yaml.safe_dump(self.to_dict(), sort_keys=False))
