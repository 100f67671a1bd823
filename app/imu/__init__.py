"""IMU sessions: parsing, validation, shank-pitch estimation, gait events, cycle constraints.

Pure numerical code: imports nothing from the web, database or worker layers.
"""

