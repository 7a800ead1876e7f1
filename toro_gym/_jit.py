"""Compiled kernels for the 1 kHz hot path.

The controller's arithmetic is a few hundred operations on arrays of at most 33 x 33; as NumPy calls
each costs about a microsecond of interpreter overhead, and the closed loop (with ``mj_step`` evicting
the caches between ticks) spent 300-400 µs per tick on them. The kernels fuse each stage's arithmetic
into one numba function (explicit loops: at these sizes BLAS dispatch costs more than the flops).
They are compiled on first use and cached on disk (``cache=True``: ``__pycache__`` beside the module,
or ``NUMBA_CACHE_DIR``).
"""

from __future__ import annotations

import numba

kernel = numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")
"""Decorator of the hot-path kernels (no Python objects inside; NumPy semantics for 1/0)."""
