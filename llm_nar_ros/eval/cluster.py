"""Episodes on Dask distributed: a LocalCluster of worker processes on this machine, or a cluster that runs already.

The evaluation commands hand their episodes to ``run_on_cluster``: each worker process builds its planner once
(``WorkerSetup``, a worker plugin: a worker that joins later, or one restarted by its nanny, builds it too) and
then runs episodes one after another; the parent gets each result as it finishes and writes it, so resuming
works as with one process. Each episode is one task with its own key: when a worker dies, the scheduler runs
its episodes again elsewhere and the parent still receives one result per episode (``as_completed`` yields every
future once). A lost worker is reported with the episodes it held (the scheduler's ``remove-worker`` event).

Workers of a cluster started by hand (``dask scheduler``; ``dask worker ADDRESS --nthreads 1`` per machine) need
this package and the files an episode reads (maps, checkpoints) at the same paths as the parent.
"""

from __future__ import annotations

import logging
import sys
import threading
import uuid
from contextlib import contextmanager
from typing import Callable, Iterator, Optional, Sequence

from distributed import Client, LocalCluster, as_completed
from distributed.diagnostics.plugin import WorkerPlugin

from ..core.errors import LlmNarError

CONNECT_TIMEOUT_S = 10.0
PLUGIN_NAME = "llm-nar-planner"


class ClusterError(LlmNarError):
    """No cluster to run on (an unreachable scheduler), or one that failed the run."""


class WorkerSetup(WorkerPlugin):
    """A Dask worker plugin: ``setup(arg)`` once in each worker process before its first episode.

    ``setup`` must be importable by name (a module-level function): it is pickled by reference. Episodes of
    one worker share what it built, so ``run`` holds a lock: a worker started with several threads still runs
    one episode at a time (the planners keep per-episode state)."""

    name = PLUGIN_NAME

    def __init__(self, setup: Callable[[object], None], arg: object):
        self._setup, self._arg = setup, arg

    def setup(self, worker) -> None:
        self._setup(self._arg)


_one_at_a_time = threading.Lock()


def _run_locked(run: Callable, job):
    with _one_at_a_time:
        return run(job)


@contextmanager
def cluster_client(workers: int, scheduler: Optional[str], *, log=None):
    """A ``distributed.Client``: on ``scheduler`` (``tcp://HOST:PORT``) when given, else on a LocalCluster of
    ``workers`` processes with one thread each. ClusterError (one line) when the scheduler cannot be reached.
    Prints the dashboard's address."""
    say = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    cluster = None
    try:
        if scheduler:
            try:
                client = Client(scheduler, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
            except (OSError, TimeoutError, ValueError) as e:
                why = str(e).splitlines()[0] if str(e) else "no reply"
                raise ClusterError(f"--scheduler {scheduler}: no Dask scheduler answers there "
                                   f"({type(e).__name__}: {why})") from None
        else:
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address="127.0.0.1:0", host="127.0.0.1",
                                   silence_logs=logging.ERROR)
            client = Client(cluster, set_as_default=False)
    except ClusterError:
        raise
    except Exception as e:   # a LocalCluster that cannot start (ports, memory): one line, not a trace
        if cluster is not None:
            cluster.close()
        raise ClusterError(f"dask: the local cluster did not start ({type(e).__name__}: {e})") from None
    try:
        n = len(client.scheduler_info(n_workers=-1).get("workers", {}))
        where = scheduler or f"a local cluster of {workers} worker processes"
        say(f"dask: {where}, {n} worker(s) now; dashboard {client.dashboard_link}")
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def run_on_cluster(client, setup: Callable[[object], None], setup_arg: object, run: Callable, jobs: Sequence,
                   names: Sequence[str], *, progress=None, log=None) -> Iterator:
    """``run(job)`` for every job on the cluster's workers (each set up once with ``setup(setup_arg)``), the
    results as they finish. ``names``: one per job, for the keys and the lost-worker messages. ``progress``:
    a tqdm-like bar updated per result. A failed episode raises its error here, as it would serially."""
    say = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    if not jobs:
        return
    client.register_plugin(WorkerSetup(setup, setup_arg), name=PLUGIN_NAME)
    run_id = uuid.uuid4().hex[:8]     # keys unique on a cluster that other runs share
    keys = [f"llm-nar-{run_id}-{i}" for i in range(len(jobs))]
    name_of = dict(zip(keys, names))
    done: set[str] = set()

    def on_event(event) -> None:
        _, msg = event
        if not isinstance(msg, dict) or msg.get("action") != "remove-worker" or msg.get("expected"):
            return
        held = list(msg.get("processing-tasks", ())) + list(msg.get("lost-computed-tasks", ()))
        ours = sorted(name_of[k] for k in held if k in name_of and k not in done)
        say(f"dask: worker {msg.get('worker')} lost; {len(ours)} episode(s) re-queued"
            + (f": {', '.join(ours)}" if ours else ""))

    client.subscribe_topic("all", on_event)
    futures = [client.submit(_run_locked, run, job, key=k, pure=False) for job, k in zip(jobs, keys)]
    try:
        for fut in as_completed(futures, loop=client.loop):
            try:
                result = fut.result()
            except Exception as e:
                if type(e).__name__ == "KilledWorker":
                    raise ClusterError(f"dask: episode {name_of[fut.key]} killed its workers again and again "
                                       f"({e})") from None
                raise
            done.add(fut.key)
            fut.release()
            if progress is not None:
                progress.update(1)
            yield result
    finally:
        client.unsubscribe_topic("all")
        for fut in futures:
            if fut.key not in done:
                fut.cancel()

