"""The POGEMA judge's episodes on Dask distributed: a LocalCluster of ``--workers`` processes, or ``--scheduler``'s.

A module of its own, so that Dask's workers import it (and judge.py, which ``upload_file`` sends them) by name:
each worker starts its own policy server once (``ServerPlugin``) and runs episodes one at a time; the parent
gets each result once as it finishes, also when a worker dies and the scheduler runs its episodes elsewhere.
Runs under .venv-pogema, like judge.py; imports nothing of llm_nar_ros.
"""

from __future__ import annotations

import atexit
import logging
import sys
import uuid
from pathlib import Path

from distributed import Client, LocalCluster, as_completed
from distributed.diagnostics.plugin import WorkerPlugin

HERE = Path(__file__).resolve().parent
_server: dict = {}


class ServerPlugin(WorkerPlugin):
    """Starts ``command`` as this worker's policy server before its first episode; closes it at exit."""

    name = "pogema-judge-server"

    def __init__(self, command: list[str], out: str, reply_timeout_s: float):
        self.command, self.out, self.reply_timeout_s = command, out, reply_timeout_s

    def setup(self, worker) -> None:
        from judge import PolicyServer

        log = Path(self.out) / f"server-{str(worker.name).replace('/', '-')}.log"
        server = PolicyServer(self.command, log, self.reply_timeout_s)
        _server["server"] = server
        atexit.register(server.close)

    def teardown(self, worker) -> None:
        server = _server.pop("server", None)
        if server is not None:
            server.close()


def episode_on_worker(config) -> dict:
    from judge import run_episode

    return run_episode(_server["server"], config)


def episodes_on_dask(args, command: list[str], out: Path, jobs: list, error_type=RuntimeError):
    """(key, result) for every (key, GridConfig) of ``jobs`` as it finishes. A failed episode, an unreachable
    scheduler or a cluster that cannot start raise ``error_type`` with one line."""
    cluster = None
    try:
        if args.scheduler:
            client = Client(args.scheduler, timeout=10, set_as_default=False)
        else:
            cluster = LocalCluster(n_workers=min(args.workers, len(jobs)), threads_per_worker=1, processes=True,
                                   host="127.0.0.1", dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR)
            client = Client(cluster, set_as_default=False)
    except (OSError, TimeoutError) as exc:
        raise error_type(f"--scheduler {args.scheduler}: no Dask scheduler answers there ({exc})") from None
    try:
        n = len(client.scheduler_info(n_workers=-1).get("workers", {}))
        print(f"judge: dask, {n} worker(s) now; dashboard {client.dashboard_link}", file=sys.stderr)
        for module in ("judge.py", "judge_dask.py"):      # workers started elsewhere import them by name
            client.upload_file(str(HERE / module), load=True)
        client.register_plugin(ServerPlugin(command, str(out), args.reply_timeout), name=ServerPlugin.name)
        run_id = uuid.uuid4().hex[:8]
        keys = {f"pogema-{run_id}-{i}": key for i, (key, _) in enumerate(jobs)}
        finished: set = set()

        def lost(event) -> None:
            msg = event[1]
            if isinstance(msg, dict) and msg.get("action") == "remove-worker" and not msg.get("expected"):
                held = [keys[k] for k in msg.get("processing-tasks", ()) if k in keys and k not in finished]
                print(f"judge: dask worker {msg.get('worker')} lost; {len(held)} episode(s) re-queued",
                      file=sys.stderr)

        client.subscribe_topic("all", lost)
        futures = [client.submit(episode_on_worker, config, key=k, pure=False) for k, (_, config) in zip(keys, jobs)]
        for fut in as_completed(futures, loop=client.loop):
            try:
                result = fut.result()
            except Exception as exc:   # the worker's error (its class lives in the worker's copy of judge.py)
                raise error_type(f"episode {keys[fut.key]}: {exc}") from None
            finished.add(fut.key)
            fut.release()
            yield keys[fut.key], result
        client.unsubscribe_topic("all")
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
