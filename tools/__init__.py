"""tools: the ``bench`` command line and the offline runners.

One BLAS thread unless the user says otherwise: every matrix here is small (14-150 states), and
a threaded BLAS on a loaded 2-core host spends more time waking its threads than computing
(measured: a report study 18.5 s wall with the default pool, 7.8 s with one thread; the node
loops' per-sample matrix-vector products stall the same way). Set before numpy is imported.
"""

import os as _os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")
