"""The Dask cluster of a study: a local cluster of one's own or a given scheduler, and the futures as they finish.

A scheduler that does not answer is a one-line error within :data:`SCHEDULER_TIMEOUT_S`; the local cluster's
workers ignore SIGINT (the client alone handles Ctrl-C) and start with :mod:`scenarios.tools.preload`.
"""
from __future__ import annotations

import io
import os
import re

import numpy as np

from ..model import ScenarioError


#: how long to wait for a given scheduler before a one-line error [s]
SCHEDULER_TIMEOUT_S = 10.0


#: most local worker processes one sweep starts
MAX_WORKERS = 256


_ADDRESS = re.compile(r"^(?:(tcp|tls|ws|wss|ucx)://)?(\[[0-9a-fA-F:.]+\]|[A-Za-z0-9][A-Za-z0-9.-]*):([0-9]{1,5})$")


def make_client(workers: int | None, scheduler: str | None):
    """A client of the given scheduler (one-line error if it does not answer as a Dask scheduler within
    :data:`SCHEDULER_TIMEOUT_S`) or of a new local cluster of ``workers`` processes.

    The local cluster's processes start with SIGINT blocked: a terminal's Ctrl-C goes to the whole process
    group, and the client alone handles it (it cancels the work and closes the cluster); a Ctrl-C while the
    cluster starts waits until it is up, then stops the study the same way."""
    import signal
    import threading

    if scheduler:
        check_scheduler(scheduler)
        _probe_scheduler(scheduler)
        from dask.distributed import Client
        try:
            return Client(scheduler, timeout=SCHEDULER_TIMEOUT_S), None
        except (OSError, TimeoutError) as exc:
            raise ScenarioError(f"cannot reach the Dask scheduler at {scheduler} within {SCHEDULER_TIMEOUT_S:g} s "
                                f"({type(exc).__name__})") from None
    n = check_workers(workers) if workers is not None else (os.cpu_count() or 1)
    import logging
    import warnings

    main = threading.current_thread() is threading.main_thread()
    previous = None
    if main:
        # multiprocessing's resource tracker, started on first use, unblocks SIGINT in the thread that starts it
        # (and so in every thread made after): start it before the mask below
        from multiprocessing import resource_tracker

        resource_tracker.ensure_running()
        # the worker processes start with SIGINT ignored (an ignored signal stays ignored across exec, and
        # Python then installs no KeyboardInterrupt handler); blocked as well in this thread, a Ctrl-C meanwhile
        # is kept pending (Linux does not discard a blocked signal) and reaches the client's handler below
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        from dask.distributed import Client, LocalCluster

        # failed runs are reported in the index and the summary; keep the workers' own tracebacks out of the
        # console, and the scheduler's "port 8787 is already in use" (a second local cluster) too
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                                   silence_logs=logging.CRITICAL,
                                   preload=["scenarios.tools.preload", "scenarios.tools.local_worker"])
        return Client(cluster), cluster
    finally:
        if main:
            signal.signal(signal.SIGINT, previous if previous is not None else signal.default_int_handler)
            signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def check_workers(workers) -> int:
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or not 1 <= workers <= MAX_WORKERS:
        raise ScenarioError(f"--workers {workers!r}: must be a whole number from 1 to {MAX_WORKERS}")
    return int(workers)


def check_scheduler(address: str) -> str:
    m = _ADDRESS.match(address.strip()) if isinstance(address, str) else None
    if not m or not 0 < int(m.group(3)) < 65536:
        raise ScenarioError(f"--scheduler {address!r}: expected an address like tcp://host:8786")
    return address


def _probe_scheduler(address: str) -> None:
    """Connect and shake hands with the scheduler within :data:`SCHEDULER_TIMEOUT_S` (a port that accepts but
    never speaks Dask otherwise hangs the client's connect far longer)."""
    import asyncio
    import threading

    from distributed.comm import connect

    outcome: list = []

    async def probe():
        comm = await asyncio.wait_for(connect(address, timeout=SCHEDULER_TIMEOUT_S), SCHEDULER_TIMEOUT_S)
        await comm.close()

    def work():
        try:
            asyncio.run(probe())
            outcome.append(None)
        except BaseException as exc:     # noqa: BLE001 -- reported below as one line
            outcome.append(exc)

    t = threading.Thread(target=work, daemon=True, name="scheduler probe")
    t.start()
    t.join(SCHEDULER_TIMEOUT_S + 2)
    exc = outcome[0] if outcome else TimeoutError()
    if exc is not None:
        raise ScenarioError(f"cannot reach the Dask scheduler at {address} within {SCHEDULER_TIMEOUT_S:g} s "
                            f"({type(exc).__name__})") from None


def close_quietly(client, cluster) -> None:
    """Close the client and a cluster of one's own without their shutdown chatter on the console."""
    import contextlib

    with contextlib.redirect_stderr(io.StringIO()):
        try:
            client.close()
        finally:
            if cluster is not None:
                cluster.close()


#: how often the client looks at Ctrl-C while it waits for the next batch [s]
POLL_S = 0.05


def completed(futures, stop):
    """The futures as they finish, each handed over the moment it does (a done-callback puts it in a queue the
    client waits on; polling with a sleep of :data:`POLL_S` made the last batch of a study wait 25 ms on
    average); KeyboardInterrupt within :data:`POLL_S` of a Ctrl-C.  Only the queue holds a finished future
    until it is handed over, so no list keeps the workers' results alive."""
    import queue

    finished: queue.SimpleQueue = queue.SimpleQueue()
    left = 0
    for fut in futures:
        fut.add_done_callback(finished.put)
        left += 1
    while left:
        if stop is not None and stop.pressed:
            raise KeyboardInterrupt
        try:
            yield finished.get(timeout=POLL_S)       # not kept in a local while the next one is awaited
        except queue.Empty:
            continue
        left -= 1
