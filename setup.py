"""Build the one C extension (the ERT core's compiled helpers); the rest is in pyproject.toml."""

import sys

from setuptools import Extension, setup

# -O3 lets the compiler vectorise the row additions (element-wise: same float32 results);
# -ffp-contract=off keeps every multiply and add rounded on its own (no fused multiply-add), as
# numpy and dlib round them, so the single-face path equals the batched one bit for bit.
flags = [] if sys.platform == "win32" else ["-O3", "-ffp-contract=off"]
setup(ext_modules=[Extension("hwcodesign.ert._native", ["hwcodesign/ert/_native.c"],
                             extra_compile_args=flags, optional=True)])
