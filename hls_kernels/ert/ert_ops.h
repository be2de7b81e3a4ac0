// ert_ops.h -- arithmetic at a declared width, model-image fields and a stream for the
// hwcodesign ERT kernel (copied into firmware/ unchanged).
//
// hwc::at<T> computes one step of the fixed-point spec and returns it as T.  The exporter
// declares every intermediate type T wide enough for the exact value of its step
// (hwcodesign.quantize.ert_widths) -- 64 bits where the spec wraps modulo 2^64 -- so the result
// is the spec's value bit for bit:
//
//  * for int64_t (the <cstdint> build) the steps go through uint64_t, modulo 2^64, as
//    fixed_point.h's helpers do, so that no signed overflow is ever undefined;
//  * for ap_int<W> (the ap_types build) they use ap_int's exact operators on the operands'
//    own widths: a product of an a-bit and a b-bit value is an a x b multiplier, which is what
//    the cost model counts DSPs for.
#ifndef HWCODESIGN_ERT_OPS_H_
#define HWCODESIGN_ERT_OPS_H_

#include <cstdint>

#include "fixed_point.h"

#if defined(__has_include)
#if __has_include(<hls_stream.h>)
#include <hls_stream.h>
#define HWC_HAVE_HLS_STREAM 1
#endif
#endif

#ifndef HWC_HAVE_HLS_STREAM
#include <deque>
namespace hls {
// A FIFO with hls::stream's read/write, for C++ builds without the Vitis HLS headers (the
// synthesis and Vitis C simulation always use the real one).
template <typename T>
class stream {
  public:
    stream() = default;
    explicit stream(const char *) {}
    void write(const T &v) { q_.push_back(v); }
    T read() {
        const T v = q_.front();
        q_.pop_front();
        return v;
    }
    bool empty() const { return q_.empty(); }

  private:
    std::deque<T> q_;
};
}  // namespace hls
#endif

namespace hwc {

// Steps at result type T (ap_int types: exact operators, the conversion to T keeps the low
// bits, which hold the whole value by the exporter's proof).
template <typename T>
struct at {
    template <typename A, typename B>
    static T mul(const A &a, const B &b) { return T(a * b); }
    template <typename A, typename B>
    static T add(const A &a, const B &b) { return T(a + b); }
    template <typename A, typename B>
    static T sub(const A &a, const B &b) { return T(a - b); }
    template <typename A>
    static T shl(const A &v, int s) { return T(T(v) << s); }
    template <typename A>
    static T asr(const A &v, int s) { return T(v >> s); }
    // clamp to the bits-bit signed range (1 <= bits <= 63)
    template <typename A>
    static T sat(const A &v, int bits) {
        const int64_t hi = (INT64_C(1) << (bits - 1)) - 1;
        const int64_t lo = -hi - 1;
        return v < lo ? T(lo) : v > hi ? T(hi) : T(v);
    }
    // the low bits of v, two's complement: T is exactly bits wide in the ap_types build
    template <typename A>
    static T wrap(const A &v, int) { return T(v); }
};

// The same steps on int64_t, modulo 2^64 (fixed_point.h).
template <>
struct at<int64_t> {
    template <typename A, typename B>
    static int64_t mul(const A &a, const B &b) {
        return hwc::mul(static_cast<int64_t>(a), static_cast<int64_t>(b));
    }
    template <typename A, typename B>
    static int64_t add(const A &a, const B &b) {
        return hwc::add(static_cast<int64_t>(a), static_cast<int64_t>(b));
    }
    template <typename A, typename B>
    static int64_t sub(const A &a, const B &b) {
        return hwc::sub(static_cast<int64_t>(a), static_cast<int64_t>(b));
    }
    template <typename A>
    static int64_t shl(const A &v, int s) { return hwc::shl(static_cast<int64_t>(v), s); }
    template <typename A>
    static int64_t asr(const A &v, int s) { return hwc::asr(static_cast<int64_t>(v), s); }
    template <typename A>
    static int64_t sat(const A &v, int bits) { return hwc::sat(static_cast<int64_t>(v), bits); }
    template <typename A>
    static int64_t wrap(const A &v, int bits) { return hwc::wrap(static_cast<int64_t>(v), bits); }
};

// The same on int32_t (leaf sums and shapes that fit 32 bits, for a faster C++ build): adds and
// shifts modulo 2^32, clamps and wraps through int64_t.
template <>
struct at<int32_t> {
    static int32_t cut(uint32_t u) {
        return u <= 0x7fffffffu ? static_cast<int32_t>(u) : -static_cast<int32_t>(~u) - 1;
    }
    template <typename A, typename B>
    static int32_t add(const A &a, const B &b) {
        return cut(static_cast<uint32_t>(static_cast<int32_t>(a)) +
                   static_cast<uint32_t>(static_cast<int32_t>(b)));
    }
    template <typename A>
    static int32_t shl(const A &v, int s) {
        return cut(static_cast<uint32_t>(static_cast<int32_t>(v)) << s);
    }
    template <typename A>
    static int32_t sat(const A &v, int bits) {
        return static_cast<int32_t>(hwc::sat(static_cast<int64_t>(v), bits));
    }
    template <typename A>
    static int32_t wrap(const A &v, int bits) {
        return static_cast<int32_t>(hwc::wrap(static_cast<int64_t>(v), bits));
    }
};

// The next `bits` bits (1..64) of a model-image element, bit `off` on, of its little-endian
// 64-bit words: unsigned, or sign-extended; `off` moves past them.
inline uint64_t take_bits(const uint64_t *w, int &off, int bits) {
    const int i = off >> 6, s = off & 63;
    uint64_t u = w[i] >> s;
    if (s + bits > 64) u |= w[i + 1] << (64 - s);
    off += bits;
    return bits >= 64 ? u : (u & ((UINT64_C(1) << bits) - 1));
}
inline int64_t take_signed(const uint64_t *w, int &off, int bits) {
    const uint64_t u = take_bits(w, off, bits);
    if (bits >= 64) return to_signed(u);
    const uint64_t sign = UINT64_C(1) << (bits - 1);
    return static_cast<int64_t>(u ^ sign) - static_cast<int64_t>(sign);
}
template <typename T>
inline T take_u(const uint64_t *w, int &off, int bits) { return T(take_bits(w, off, bits)); }
template <typename T>
inline T take_s(const uint64_t *w, int &off, int bits) { return T(take_signed(w, off, bits)); }
// An element of one field (from bit 0).
template <typename T>
inline T first_u(const uint64_t *w, int bits) {
    int off = 0;
    return take_u<T>(w, off, bits);
}
template <typename T>
inline T first_s(const uint64_t *w, int bits) {
    int off = 0;
    return take_s<T>(w, off, bits);
}

// Bytes of an index of n items, packed: ceil(ceil(log2 n) / 8), at least 1 (the operation
// counters' byte counts, hwcodesign.bitwidth.index_byte_count).
inline int index_bytes(int64_t n) {
    int bits = 1;
    while ((INT64_C(1) << bits) < n) ++bits;
    return (bits + 7) / 8;
}

}  // namespace hwc

#endif  // HWCODESIGN_ERT_OPS_H_
