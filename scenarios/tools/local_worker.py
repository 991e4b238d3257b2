"""Preload of the sweep's own local workers only: they ignore SIGINT.

A terminal's Ctrl-C goes to the whole process group, workers included; the client alone handles it (it
cancels the work, writes what finished and closes the cluster), so a worker has nothing to do with it but
print a traceback.  The workers the client starts inherit the ignored signal already; this covers a worker
the nanny restarts later.  Not for workers a user starts by hand (``dask worker``): they keep their Ctrl-C.
"""
import signal
import threading

if threading.current_thread() is threading.main_thread():
    signal.signal(signal.SIGINT, signal.SIG_IGN)
