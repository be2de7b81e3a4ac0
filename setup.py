"""Build the C extensions (the ERT core's compiled helpers); the rest is in pyproject.toml.

``_native``: the .dat tokenizer, the forest walk and two training loops; ``_train``: the
trainer's split search with its own threads (pthreads).  Both are optional: without a C
compiler the numpy twins compute the same results.
"""

import sys

from setuptools import Extension, setup

# -O3 lets the compiler vectorise the row additions (element-wise: same float32 results);
# -ffp-contract=off keeps every multiply and add rounded on its own (no fused multiply-add), as
# numpy and dlib round them: the single-face path equals the batched one bit for bit, and the
# trainer's split scores round as its numpy twin's do.
flags = [] if sys.platform == "win32" else ["-O3", "-ffp-contract=off"]
threads = [] if sys.platform == "win32" else ["-pthread"]
setup(ext_modules=[
    Extension("hwcodesign.ert._native", ["hwcodesign/ert/_native.c"],
              extra_compile_args=flags, optional=True),
    Extension("hwcodesign.ert._train", ["hwcodesign/ert/_train.c"],
              extra_compile_args=flags + threads, extra_link_args=threads,
              optional=True),
])
