// A stub of XRT's native C++ API (xrt::bo): a buffer object is host memory (see xrt_device.h).
#ifndef HWCODESIGN_XRT_STUB_BO_H_
#define HWCODESIGN_XRT_STUB_BO_H_

#include <cstddef>
#include <cstring>
#include <memory>
#include <vector>

#include "xrt/xrt_device.h"

enum xclBOSyncDirection { XCL_BO_SYNC_BO_TO_DEVICE = 0, XCL_BO_SYNC_BO_FROM_DEVICE = 1 };

namespace xrt {

using memory_group = int;

class bo {
  public:
    bo(const device &, std::size_t size, memory_group)
        : data_(std::make_shared<std::vector<unsigned char>>(size + 64)) {}
    void write(const void *src) { std::memcpy(ptr(), src, size()); }
    void write(const void *src, std::size_t size, std::size_t seek) {
        std::memcpy(ptr() + seek, src, size);
    }
    void read(void *dst) const { std::memcpy(dst, ptr(), size()); }
    void sync(xclBOSyncDirection) {}
    template <typename T>
    T map() { return reinterpret_cast<T>(ptr()); }
    std::size_t size() const { return data_->size() - 64; }
    // the host address the stub kernel call passes on (64-byte aligned)
    unsigned char *ptr() const {
        const std::size_t base = reinterpret_cast<std::size_t>(data_->data());
        return data_->data() + ((64 - base % 64) % 64);
    }

  private:
    std::shared_ptr<std::vector<unsigned char>> data_;
};

}  // namespace xrt

#endif  // HWCODESIGN_XRT_STUB_BO_H_
