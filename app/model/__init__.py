"""The PPCLMP gait model (seed Chapter 2 forward mode, Chapter 3 inverse mode).

Pure numerical code: imports nothing from the web, database or worker layers.
"""

from app.numba_cache import use_versioned_numba_cache

# before any module of this package compiles: its numba kernels are cached per version of the
# sources (app.numba_cache: numba alone revalidates a cached function by its own file only)
use_versioned_numba_cache()
