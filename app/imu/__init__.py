"""IMU sessions: parsing, validation, shank-pitch estimation, gait events, cycle constraints.

Pure numerical code: imports nothing from the web, database or worker layers.
"""

from app.numba_cache import use_versioned_numba_cache

# before any module of this package compiles: its numba readers and filters are cached per
# version of the sources (app.numba_cache: numba alone revalidates a cached function by its
# own file only)
use_versioned_numba_cache()
