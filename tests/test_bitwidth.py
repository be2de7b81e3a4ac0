"""hwcodesign.bitwidth: every value below is worked out by hand from the definition in the
comment beside it, not taken from the code."""

from __future__ import annotations

import numpy as np
import pytest

from hwcodesign.bitwidth import (
    byte_count,
    container_bits,
    container_bytes,
    index_bits,
    index_byte_count,
    index_container_bytes,
    signed_bits,
    unsigned_bits,
)


@pytest.mark.parametrize("values, bits", [
    ([], 1),                      # nothing to hold: still a 1-bit type
    ([0], 1),                     # 1 bit holds -1..0
    ([-1], 1),
    ([1], 2),                     # 2 bits hold -2..1
    ([-2, 1], 2),
    ([-3], 3),                    # 3 bits hold -4..3
    ([127, -128], 8),             # the int8 range exactly
    ([128], 9),                   # one past int8
    ([-129], 9),
    ([-5, -7], 4),                # all negative: 4 bits hold -8..7
    ([[3, -4], [0, 2]], 3),       # any shape
    ([2**63 - 1, -2**63], 64),    # int64 exactly
    ([2**63], 65),                # beyond 64 bits, as Python integers
    ([-2**100], 101),
])
def test_signed_bits(values, bits):
    assert signed_bits(values) == bits


def test_signed_bits_of_numpy_arrays():
    assert signed_bits(np.array([-32768, 32767], np.int16)) == 16
    assert signed_bits(np.zeros((0, 2), np.int64)) == 1
    assert signed_bits(np.array([255], np.uint8)) == 9      # 255 needs a sign bit on top of 8


@pytest.mark.parametrize("value, bits", [
    (0, 1), (1, 1), (2, 2), (3, 2), (255, 8), (256, 9), (2**64 - 1, 64), (2**64, 65)])
def test_unsigned_bits(value, bits):
    assert unsigned_bits(value) == bits


@pytest.mark.parametrize("count, bits", [
    (0, 1), (1, 1),               # an empty or one-entry table still has an index type
    (2, 1),                       # indices 0, 1
    (3, 2), (4, 2),               # indices up to 3
    (5, 3),
    (256, 8), (257, 9),           # indices up to 255, then 256
    (65536, 16), (65537, 17),
    (2**64, 64), (2**64 + 1, 65),
    (np.int64(300), 9),           # numpy integers too
])
def test_index_bits(count, bits):
    assert index_bits(count) == bits


@pytest.mark.parametrize("bits, count", [
    (0, 0), (1, 1), (8, 1), (9, 2), (16, 2), (17, 3), (24, 3), (25, 4), (64, 8), (65, 9),
    (100, 13)])
def test_byte_count_is_the_packed_ceiling(bits, count):
    assert byte_count(bits) == count


@pytest.mark.parametrize("bits, width", [
    (0, 8), (1, 8), (8, 8), (9, 16), (16, 16), (17, 32), (24, 32), (32, 32), (33, 64), (64, 64)])
def test_container_is_a_standard_type(bits, width):
    assert container_bits(bits) == width
    assert container_bytes(bits) == width // 8


def test_the_two_byte_sizes_differ_where_they_should():
    # a 24-bit value packs into 3 bytes but lives in an int32_t; at 8 and 16 bits they agree
    assert (byte_count(24), container_bytes(24)) == (3, 4)
    assert (byte_count(40), container_bytes(40)) == (5, 8)
    assert (byte_count(16), container_bytes(16)) == (2, 2)


@pytest.mark.parametrize("count, packed, container", [
    (0, 1, 1), (1, 1, 1), (256, 1, 1),        # 8 index bits
    (257, 2, 2), (65536, 2, 2),               # 9 and 16 bits
    (65537, 3, 4),                            # 17 bits: 3 bytes packed, a uint32_t
    (2**24 + 1, 4, 4),                        # 25 bits
    (2**32 + 1, 5, 8),                        # 33 bits
])
def test_index_byte_sizes(count, packed, container):
    assert index_byte_count(count) == packed
    assert index_container_bytes(count) == container


@pytest.mark.parametrize("call", [
    lambda: unsigned_bits(-1), lambda: index_bits(-1), lambda: byte_count(-1),
    lambda: container_bits(-1), lambda: container_bits(65), lambda: container_bytes(65),
    lambda: index_container_bytes(2**64 + 1)])
def test_out_of_range_arguments_are_refused(call):
    with pytest.raises(ValueError):
        call()
