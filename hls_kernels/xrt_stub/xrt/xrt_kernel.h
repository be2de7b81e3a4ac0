// A stub of XRT's native C++ API (xrt::kernel, xrt::run): a kernel call runs the kernel's C++
// at once, through xrt_stub::invoke, which the test build defines (see xrt_device.h).
#ifndef HWCODESIGN_XRT_STUB_KERNEL_H_
#define HWCODESIGN_XRT_STUB_KERNEL_H_

#include <cstdint>
#include <string>
#include <vector>

#include "xrt/xrt_bo.h"
#include "xrt/xrt_device.h"

namespace xrt_stub {
// One kernel argument: a buffer's host address or a scalar.
struct value {
    void *pointer;
    int64_t scalar;
};
inline value as_value(const xrt::bo &b) { return value{b.ptr(), 0}; }
inline value as_value(int v) { return value{nullptr, v}; }
// Defined by the test build: calls the kernel `name` with `args`.
void invoke(const std::string &name, const std::vector<value> &args);
}  // namespace xrt_stub

namespace xrt {

class run {
  public:
    void wait() {}
};

class kernel {
  public:
    kernel(const device &, const uuid &, const std::string &name) : name_(name) {}
    memory_group group_id(int argument) const { return argument; }
    template <typename... Args>
    run operator()(const Args &...args) const {
        xrt_stub::invoke(name_, std::vector<xrt_stub::value>{xrt_stub::as_value(args)...});
        return run();
    }

  private:
    std::string name_;
};

}  // namespace xrt

#endif  // HWCODESIGN_XRT_STUB_KERNEL_H_
