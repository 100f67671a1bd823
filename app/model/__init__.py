"""The PPCLMP gait model (seed Chapter 2 forward mode, Chapter 3 inverse mode).

Pure numerical code: imports nothing from the web, database or worker layers.
"""

