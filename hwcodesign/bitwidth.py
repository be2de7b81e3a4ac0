"""Bit widths and byte sizes of integers: one function per meaning, shared by every stage.

Two byte sizes are easy to confuse, so they have different names:

- :func:`byte_count` is ``ceil(bits / 8)``: the whole bytes that ``bits`` bits occupy when
  packed (a 24-bit value takes 3).  The emulators' and estimators' memory-traffic counts use it.
- :func:`container_bytes` is 1, 2, 4 or 8: the bytes of the narrowest standard integer type
  (``int8_t`` ... ``int64_t``) that holds ``bits`` bits (a 24-bit value takes 4).  Generated C
  types, binary files and ports use it.

Widths are of two's-complement (:func:`signed_bits`) or unsigned (:func:`unsigned_bits`,
:func:`index_bits`) integers.  Arguments must be integers (Python or numpy); a width below 0 or
a count below 0 is a ValueError, since no caller can mean it.
"""

from __future__ import annotations

import numpy as np

#: The widths of the standard integer types, narrowest first.
CONTAINER_BITS = (8, 16, 32, 64)


def signed_bits(values) -> int:
    """Bits of the narrowest two's-complement integer that holds every value of ``values``
    (any array-like of integers, of any size): the least b >= 1 with
    -2^(b-1) <= v <= 2^(b-1) - 1.  0 and -1 need 1 bit, 1 needs 2, -128..127 need 8, 128
    needs 9; no values need 1.  Python integers beyond 64 bits are measured exactly."""
    a = np.asarray(values)
    if a.size == 0:
        return 1
    lo, hi = int(a.min()), int(a.max())
    # v >= 0 needs v.bit_length() + 1 bits, v < 0 needs (-v - 1).bit_length() + 1
    return max(hi.bit_length() if hi >= 0 else 0, (-lo - 1).bit_length() if lo < 0 else 0) + 1


def unsigned_bits(value: int) -> int:
    """Bits of the narrowest unsigned integer that holds ``value`` >= 0 (at least 1): 0 and 1
    need 1 bit, 255 needs 8, 256 needs 9, 2^64 needs 65.  ValueError for a negative value."""
    v = int(value)
    if v < 0:
        raise ValueError(f"unsigned_bits of a negative value ({v})")
    return max(1, v.bit_length())


def index_bits(count: int) -> int:
    """Bits of the narrowest unsigned integer that indexes ``count`` items, 0 .. count - 1 (at
    least 1): ``ceil(log2(count))``, and 1 for a count of 0 or 1 (a one-entry table still has
    an index type).  2 -> 1, 3 -> 2, 256 -> 8, 257 -> 9.  ValueError for a negative count."""
    n = int(count)
    if n < 0:
        raise ValueError(f"index_bits of a negative count ({n})")
    return unsigned_bits(max(0, n - 1))


def byte_count(bits: int) -> int:
    """Whole bytes that ``bits`` bits occupy, packed: ``ceil(bits / 8)``.  0 -> 0 (a field
    that is absent takes no bytes), 1..8 -> 1, 9 -> 2, 24 -> 3, 65 -> 9: no upper limit.
    ValueError for negative bits."""
    b = int(bits)
    if b < 0:
        raise ValueError(f"byte_count of negative bits ({b})")
    return -(-b // 8)


def container_bits(bits: int) -> int:
    """Width of the narrowest standard integer type (8, 16, 32 or 64 bits) that holds ``bits``
    bits: 0..8 -> 8, 9..16 -> 16, 17..32 -> 32, 33..64 -> 64.  ValueError above 64 bits (no
    standard type holds them) and for negative bits."""
    b = int(bits)
    if b < 0:
        raise ValueError(f"container_bits of negative bits ({b})")
    for width in CONTAINER_BITS:
        if b <= width:
            return width
    raise ValueError(f"no standard integer type holds {b} bits")


def container_bytes(bits: int) -> int:
    """Bytes of the narrowest standard integer type that holds ``bits`` bits: 1, 2, 4 or 8
    (0..8 -> 1, 9..16 -> 2, 17..32 -> 4, 33..64 -> 8).  ValueError above 64 bits and for
    negative bits (see :func:`container_bits`)."""
    return container_bits(bits) // 8


def index_byte_count(count: int) -> int:
    """Whole bytes of an index of ``count`` items, packed: ``byte_count(index_bits(count))``
    (1 up to 256 items, 2 up to 65536, 3 up to 2^24).  ValueError for a negative count."""
    return byte_count(index_bits(count))


def index_container_bytes(count: int) -> int:
    """Bytes of the narrowest standard unsigned type that indexes ``count`` items:
    ``container_bytes(index_bits(count))`` (1 up to 256 items, 2 up to 65536, 4 up to 2^32,
    8 up to 2^64; ValueError beyond, and for a negative count)."""
    return container_bytes(index_bits(count))
