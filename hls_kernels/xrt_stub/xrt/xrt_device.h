// A stub of XRT's native C++ API (xrt::device), for compiling and running a generated host
// program on a CPU: hwcodesign's tests build the host program against these headers, with the
// kernel's C++ linked in its place.  Not XRT: only the calls the generated programs make.
#ifndef HWCODESIGN_XRT_STUB_DEVICE_H_
#define HWCODESIGN_XRT_STUB_DEVICE_H_

#include <fstream>
#include <stdexcept>
#include <string>

namespace xrt {

struct uuid {
    std::string xclbin;
};

class device {
  public:
    explicit device(unsigned int index) : index_(index) {}
    // The "xclbin" must exist (the stub reads nothing from it).
    uuid load_xclbin(const std::string &path) {
        std::ifstream in(path);
        if (!in) throw std::runtime_error("xrt stub: no xclbin " + path);
        return uuid{path};
    }

  private:
    unsigned int index_;
};

}  // namespace xrt

#endif  // HWCODESIGN_XRT_STUB_DEVICE_H_
