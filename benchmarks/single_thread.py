"""One BLAS thread for the benchmarks: import this first, before numpy. The matrices are small,
and on a 2-core machine OpenBLAS's spinning worker threads oversubscribe the cores (the sittings
then differ by the machine's load). ``import micromacro`` sets no environment variables."""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
