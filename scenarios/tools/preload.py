"""Worker preload: import the runner and the physics' heavy dependencies when a Dask worker starts.

``dask worker tcp://SCHEDULER:8786 --preload scenarios.tools.preload`` (the sweep's own local cluster does the
same), so that the first run of a study does not pay for importing scipy and the runner.
"""
import numpy  # noqa: F401
import scipy.integrate  # noqa: F401
import scipy.linalg  # noqa: F401
import scipy.optimize  # noqa: F401

import scenarios.master  # noqa: F401
import scenarios.run  # noqa: F401
import scenarios.tools.sweep  # noqa: F401


def dask_setup(worker=None):
    """Dask's preload hook (the imports above are the work)."""
