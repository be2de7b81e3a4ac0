"""Build the C extensions (the ERT core's compiled helpers); the rest is in pyproject.toml.

``_native``: the .dat tokenizer, the forest walk and two training loops; ``_train``: the
trainer's split search with its own threads (pthreads).  Both are optional: without a C
compiler the numpy twins compute the same results.
"""

import sys

from setuptools import Extension, setup

# -O3 lets the compiler vectorise the row additions (element-wise: same float32 results).
flags = [] if sys.platform == "win32" else ["-O3"]
threads = [] if sys.platform == "win32" else ["-pthread"]
# the trainer's split scores must round as numpy's twin does: no fused multiply-adds
exact = [] if sys.platform == "win32" else ["-ffp-contract=off"]
setup(ext_modules=[
    Extension("hwcodesign.ert._native", ["hwcodesign/ert/_native.c"],
              extra_compile_args=flags, optional=True),
    Extension("hwcodesign.ert._train", ["hwcodesign/ert/_train.c"],
              extra_compile_args=flags + threads + exact, extra_link_args=threads,
              optional=True),
])
