"""Single-threaded BLAS for the MPC's small dense algebra.

The MPC matrices are tiny (30 x 30 Hessians, 12 x 30 Jacobians); a
multi-threaded OpenBLAS spends more time waking threads than computing
(measured on the 2-core VM: ``eigh`` of 30 x 30 0.44 ms with 2 threads vs
0.11 ms with 1, and every SQP iteration ~2x slower). The reference benchmark
(mpc-benchmark.md) also ran with single-threaded BLAS. ``single_thread_blas()``
sets numpy's bundled OpenBLAS (and scipy's, if installed) to one thread through
its C API (no extra dependency); it is process-wide, idempotent, and a no-op when
the library or symbol is not found (e.g. another BLAS vendor: then set
OPENBLAS_NUM_THREADS=1).
"""

from __future__ import annotations

import ctypes
import glob
import os

_done: bool | None = None


def single_thread_blas() -> bool:
    """Set numpy's OpenBLAS to one thread; returns whether it succeeded."""
    global _done
    if _done is not None:
        return _done
    _done = False
    import numpy as np

    base = os.path.dirname(os.path.dirname(np.__file__))
    # numpy's OpenBLAS (the MPC); scipy's own copy too when installed (only the
    # benchmark's SLSQP uses it; the reference run was single-threaded throughout)
    for libdir in ("numpy.libs", "scipy.libs"):
        for path in glob.glob(os.path.join(base, libdir, "*openblas*.so*")):
            try:
                lib = ctypes.CDLL(path)
            except OSError:
                continue
            for name in ("scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads",
                         "openblas_set_num_threads64_", "openblas_set_num_threads"):
                fn = getattr(lib, name, None)
                if fn is not None:
                    fn(ctypes.c_int(1))
                    if libdir == "numpy.libs":
                        _done = True
                    break
    return _done
