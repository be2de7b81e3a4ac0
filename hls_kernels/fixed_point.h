// fixed_point.h -- integer helpers of the hwcodesign fixed-point kernels.
//
// Shared by every generated HLS project (copied into firmware/ unchanged).  The arithmetic of a
// kernel is specified on two's-complement 64-bit integers (numpy int64 in the bit-exact Python
// emulator); these helpers give the C++ kernel exactly the same results without relying on
// anything the C++14 standard leaves undefined:
//
//  * Signed overflow is undefined behaviour in C++, while numpy int64 arithmetic wraps modulo
//    2^64.  Where a product or sum can exceed 64 bits for some (hostile) input, the kernel uses
//    add/sub/mul/shl below, which compute in uint64_t (well defined, modulo 2^64) and convert
//    back with to_signed(), so that both sides agree on every input.
//  * Left shifts of negative values are undefined before C++20; shl() shifts the uint64_t bits.
//  * asr(): ">>" on a negative signed value is implementation-defined before C++20.  GCC, Clang
//    and Vitis HLS all define it as an arithmetic shift (sign-filling, i.e. floor division by
//    2^s), which is what the spec means by ">>"; asr() relies on that and says so in one place.
//
// All helpers are small constexpr inline functions: HLS inlines them into plain wires, shifts
// by constants and adders.
#ifndef HWCODESIGN_FIXED_POINT_H_
#define HWCODESIGN_FIXED_POINT_H_

#include <cstdint>

namespace hwc {

// uint64_t -> int64_t modulo 2^64 (the conversion itself is implementation-defined before
// C++20, this form is not; compilers reduce it to nothing).
constexpr int64_t to_signed(uint64_t u) {
    return u <= static_cast<uint64_t>(INT64_MAX)
               ? static_cast<int64_t>(u)
               : -static_cast<int64_t>(~u) - 1;
}

// a + b, a - b, a * b and a << s modulo 2^64, as numpy int64 computes them.
constexpr int64_t add(int64_t a, int64_t b) {
    return to_signed(static_cast<uint64_t>(a) + static_cast<uint64_t>(b));
}
constexpr int64_t sub(int64_t a, int64_t b) {
    return to_signed(static_cast<uint64_t>(a) - static_cast<uint64_t>(b));
}
constexpr int64_t mul(int64_t a, int64_t b) {
    return to_signed(static_cast<uint64_t>(a) * static_cast<uint64_t>(b));
}
constexpr int64_t shl(int64_t v, int s) {  // 0 <= s < 64
    return to_signed(static_cast<uint64_t>(v) << s);
}

// Arithmetic shift right, 0 <= s < 64: floor(v / 2^s), also for negative v.  Implementation-
// defined before C++20 for negative v, and arithmetic in GCC, Clang and Vitis HLS (C++20 makes
// it the rule).
constexpr int64_t asr(int64_t v, int s) {
    return v >> s;
}

// Clamp v to the bits-bit signed range, 1 <= bits <= 63.
constexpr int64_t sat(int64_t v, int bits) {
    return v < -(INT64_C(1) << (bits - 1))      ? -(INT64_C(1) << (bits - 1))
           : v > (INT64_C(1) << (bits - 1)) - 1 ? (INT64_C(1) << (bits - 1)) - 1
                                                : v;
}

// The low bits bits of v as a two's-complement bits-bit integer, 1 <= bits <= 64; computed in
// uint64_t so that no signed operation can overflow.
constexpr int64_t wrap(int64_t v, int bits) {
    return bits >= 64 ? v
                      : to_signed(((static_cast<uint64_t>(v) + (UINT64_C(1) << (bits - 1))) &
                                   ((UINT64_C(1) << bits) - 1)) -
                                  (UINT64_C(1) << (bits - 1)));
}

}  // namespace hwc

#endif  // HWCODESIGN_FIXED_POINT_H_
