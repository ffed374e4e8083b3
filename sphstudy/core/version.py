"""The package's version and the moment it was first imported: a leaf every layer may read.

They live here rather than in ``sphstudy/__init__`` so that the modules that record them
(the store's provenance, the runner's start-up time) import nothing above their layer:
the package's ``__init__`` serves the public API on demand, which would otherwise close
an import cycle through it.
"""

import time

__version__ = "0.1.0"
IMPORTED = time.perf_counter()  # for start-up times where /proc is not there
