"""Running one task per map on Dask (``--scheduler``), shared by ``domega compare`` and ``domega prefilter``.

``--scheduler`` is ``sync`` (in this process), ``local`` (a LocalCluster of up to two worker
processes, one thread each) or the address of a running Dask scheduler. A task runs in a worker
process, where neither the user's terminal nor the warnings filter can see it: :func:`with_warnings`
runs it and returns the warnings it raised as (category name, message), and :func:`rewarn` raises
them again in the client. :func:`dask_client` opens the client (its cluster too, for ``local``) with
Dask's own log lines silenced, and closes both however the block ends.

Dask is imported only when a scheduler other than ``sync`` is used (issue 13, item 3).
"""

from __future__ import annotations

import logging
from contextlib import contextmanager

from ..errors import DomegaError


def with_warnings(fn, *args, **kwargs):
    """(fn(*args, **kwargs), the warnings it raised as a list of distinct (category name, message))."""
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = fn(*args, **kwargs)
    return result, list(dict.fromkeys((w.category.__name__, str(w.message)) for w in caught))


def rewarn(caught: list[tuple[str, str]]) -> None:
    """Raise again, in this process, the warnings a task returned (:func:`with_warnings`)."""
    import builtins
    import warnings

    from ..errors import DomegaWarning

    for name, message in caught:
        category = DomegaWarning if name == DomegaWarning.__name__ else getattr(builtins, name, UserWarning)
        if not (isinstance(category, type) and issubclass(category, Warning)):
            category = UserWarning
        warnings.warn(message, category, stacklevel=2)


def worker_tick(topic: str, n: int = 1) -> None:
    """Progress from a Dask worker: an event the client's bar subscribes to."""
    from distributed import get_worker

    get_worker().log_event(topic, n)


def _start_resource_tracker() -> None:
    """Start multiprocessing's resource tracker with its leak warnings off: when Ctrl-C stops the
    Dask workers mid-task, it reports the semaphores of Dask's queues on the user's stderr."""
    import sys
    from multiprocessing import resource_tracker

    option = "ignore:resource_tracker:UserWarning"
    sys.warnoptions.append(option)  # the tracker process is started with this process's -W options
    try:
        resource_tracker.ensure_running()
    finally:
        sys.warnoptions.remove(option)


def _quiet_dask():
    """Silence the ``distributed`` loggers of this process; returns the function that restores them."""
    loggers = [logging.getLogger(n) for n in ("distributed", "tornado", "asyncio")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL + 1)

    def restore():
        for lg, level in zip(loggers, levels):
            lg.setLevel(level)

    return restore


def connect(scheduler: str, n_tasks: int):
    """(client, cluster or None) for ``scheduler``, or a DomegaError naming --scheduler."""
    from dask.distributed import Client, LocalCluster

    if scheduler == "local":
        import signal
        import threading

        # The worker processes are started with Ctrl-C ignored (an ignored signal stays ignored in a
        # child; a blocked one does not stay blocked through multiprocessing's spawn): Ctrl-C at a
        # terminal reaches the whole process group, and a worker would print its own traceback.
        # The cost: a Ctrl-C in the few seconds the cluster takes to start is lost.
        main = threading.current_thread() is threading.main_thread()
        old = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
        cluster = None
        try:
            _start_resource_tracker()
            cluster = LocalCluster(n_workers=min(2, n_tasks), threads_per_worker=1, processes=True,
                                   dashboard_address=":0",  # None still binds 8787
                                   silence_logs=logging.CRITICAL)  # the workers' log lines are Dask's, not ours
            if main:
                main = False
                signal.signal(signal.SIGINT, old)
            return Client(cluster), cluster
        except BaseException:
            if cluster is not None:
                cluster.close()
            raise
        finally:
            if main:
                signal.signal(signal.SIGINT, old)
    import re

    if not re.fullmatch(r"(tcp|tls|ws|wss|ucx|inproc)://\S+|[^\s/:]+:\d+", scheduler):
        # Refused before a Client is made: a half-made one is closed by the garbage collector,
        # 20 s later and wherever it runs (in a forked child, a timeout on stderr).
        raise DomegaError(f"--scheduler {scheduler}: not 'local', 'sync' or a Dask scheduler address such as "
                          f"tcp://host:8786")
    try:
        return Client(scheduler, timeout=10), None
    except (OSError, TimeoutError) as e:
        raise DomegaError(f"--scheduler {scheduler}: cannot reach the Dask scheduler ({e})") from None
    except (ValueError, TypeError) as e:
        raise DomegaError(f"--scheduler {scheduler}: not 'local', 'sync' or a Dask scheduler address such as "
                          f"tcp://host:8786 ({e})") from None


def check_scheduler(scheduler: str) -> None:
    """Refuse a bad or unreachable scheduler address before any output is touched (``sync`` and
    ``local`` need no check)."""
    if scheduler not in ("sync", "local"):
        connect(scheduler, 1)[0].close()


@contextmanager
def dask_client(scheduler: str, n_tasks: int):
    """The Dask client for ``scheduler`` (:func:`connect`), with Dask's own log lines (e.g. workers
    killed on Ctrl-C, which are not the user's) silenced while it is open; closed, with its cluster,
    however the block ends."""
    quiet = _quiet_dask()
    try:
        client, cluster = connect(scheduler, n_tasks)
    except BaseException:
        quiet()
        raise
    try:
        yield client
    finally:
        try:
            client.close()
            if cluster is not None:
                cluster.close()
        finally:
            quiet()
