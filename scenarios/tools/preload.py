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
# what a worker's first run imported besides (a fresh worker's first run took 125-142 ms against 5 ms for the
# others): the circuits and the references a scenario is resolved with, FMPy's model-description reader and
# the papers' scenario hooks
import components.adapters.StateFeedbackController  # noqa: F401  (its defaults: the controller's parameters)
import fmpy.validation  # noqa: F401
import lxml.etree  # noqa: F401
import scenarios.circuit  # noqa: F401
import scenarios.one_ode  # noqa: F401
import scenarios.papers.kim_hooks  # noqa: F401
import scenarios.papers.reproduce_kim  # noqa: F401  (kim_hooks' metrics)
import scenarios.reference  # noqa: F401


#: A run's co-simulation is a long stretch of Python on the worker's task thread.  Every time the worker's
#: event-loop thread wakes, it takes the GIL from that thread, and its system and memory monitors read /proc
#: files, dropping and retaking the GIL for each read: about 500 forced GIL hand-overs per 100 runs here, which
#: made each run 60 % slower in a worker than in a plain process (28 ms against 16.5 ms median, velocity_step
#: of 0.02 s).  A worker started with this preload samples less often (periods in ms below; Dask's defaults
#: are 20, 100 and 500 ms) and runs without the statistical profiler, which samples the task thread's stack
#: every 10 ms.  Memory limits are still enforced, once a second; the dashboard shows no per-task profile.
WORKER_CALLBACK_PERIODS_MS = {"tick": 1000.0, "memory_monitor": 1000.0, "monitor": 5000.0}
STOPPED_WORKER_CALLBACKS = ("profile", "profile-cycle")

#: A worker holds some 110,000 objects the garbage collector tracks (Dask, tornado, numpy, scipy), and each
#: full collection walks all of them: measured with a heap of that size, about 1.1 ms per short run went to
#: collections, 0.33 ms once the objects present after start-up are frozen (``gc.freeze``: moved to a
#: permanent generation; everything created later is collected as before).
FREEZE_HEAP = True


def dask_setup(worker=None):
    """Dask's preload hook: the imports above, and a worker that leaves its task thread alone
    (:data:`WORKER_CALLBACK_PERIODS_MS`, :data:`STOPPED_WORKER_CALLBACKS`, :data:`FREEZE_HEAP`)."""
    import gc

    if FREEZE_HEAP:
        gc.freeze()
    callbacks = getattr(worker, "periodic_callbacks", None)
    if not callbacks:
        return
    for key in STOPPED_WORKER_CALLBACKS:
        callback = callbacks.pop(key, None)
        if callback is not None:
            callback.stop()
    for key, period_ms in WORKER_CALLBACK_PERIODS_MS.items():
        callback = callbacks.get(key)
        if callback is not None:
            callback.callback_time = max(callback.callback_time, period_ms)
