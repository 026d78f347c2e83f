"""Where units of work run: in this process, on spawned local processes, or on a Ray cluster;
and how many compute threads each worker gets (DESIGN §10: workers and threads multiply).

Used by ``pixnav-gen`` (capacity probes, shards) and ``pixnav-bench`` (rollout batches). Results
come back in completion order with their position, so callers order them themselves: output
never depends on which worker finished first. A unit's arguments and result travel to and from
spawned processes and Ray tasks by pickle: frozen dataclasses (``planning.ShardPlan``,
``rollout_batch.BatchJob``, ...), never dicts to rebuild.

Thread counts: ``available_cores`` and ``threads_per_worker`` say how many, ``set_threads`` gives
them to a process; ``pixnav-train`` takes its per-process count from the same two helpers.

Faults on Ray: a task whose worker process or node is lost runs again, up to ``retries`` times
(Ray's ``max_retries``); of the errors a task raises, only Ray's own actor errors are retried
(its progress queue unreachable: ``retry_exceptions``). A unit must therefore be idempotent:
a shard is written under a temporary name of its own attempt and renamed, so a rerun writes
the same bytes again. The toolkit's own errors and any other exception would recur and are not
retried; a task still lost after its retries ends the map with one WorkerError line.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading

from .errors import PixNavError, UsageError, WorkerError, one_line

#: seconds between progress polls while waiting on workers
POLL_SECONDS = 0.2

#: times a Ray task lost with its worker or node runs again (``pixnav-gen --ray-retries``)
DEFAULT_RAY_RETRIES = 3


def available_cores() -> int:
    """Cores this process may run on (its CPU affinity, else os.cpu_count())."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


def threads_per_worker(workers: int, cores: int | None = None) -> int:
    """max(1, cores // workers): the threads each of ``workers`` processes may use."""
    return max(1, (cores or available_cores()) // max(1, workers))


def set_threads(n: int, env: bool = True) -> None:
    """Give this process ``n`` compute threads: torch at once (when loaded); with ``env`` also
    OMP_NUM_THREADS and NUMBA_NUM_THREADS for what loads later (worker processes only: the
    caller's environment is left alone in-process). Open3D takes its count per Renderer
    (``scene_context``); the package's numba kernels are serial, and asking numba for a thread
    count would start its threading layer for nothing."""
    n = max(1, int(n))
    if env:
        os.environ["OMP_NUM_THREADS"] = str(n)
        os.environ["NUMBA_NUM_THREADS"] = str(n)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(n)


class _Callback:
    """A queue stand-in for in-process work: ``put(n)`` calls ``fn(n)`` at once."""

    def __init__(self, fn):
        self.fn = fn

    def put(self, n) -> None:
        self.fn(n)


_WORKER_QUEUE = None


#: glibc's M_MMAP_THRESHOLD (mallopt): allocations of this many bytes or more get pages of
#: their own, which go back to the system when freed
MMAP_THRESHOLD = 1 << 20


def return_freed_memory() -> bool:
    """Have glibc map every allocation of 1 MiB or more on its own (a fixed M_MMAP_THRESHOLD).
    By default the threshold grows to 32 MiB after the first large free, so a worker that
    decoded a scene's textures and packed them keeps the freed decodes as resident memory.
    Worker processes only; False where the C library is not glibc."""
    try:
        libc = ctypes.CDLL("libc.so.6")
        return bool(libc.mallopt(-3, MMAP_THRESHOLD))  # M_MMAP_THRESHOLD = -3
    except (OSError, AttributeError):
        return False


def _init_worker(threads: int, queue) -> None:
    """Pool initializer: thread counts before any heavy import, freed memory returned to the
    system, and the progress queue. Ctrl-C at a terminal reaches the whole process group: the
    workers leave it to the parent, which stops them (``Executor._stop_pool``)."""
    global _WORKER_QUEUE
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    set_threads(threads, env=True)
    return_freed_memory()
    _WORKER_QUEUE = queue


def _pool_task(fn, args: tuple, threads: int):
    return fn(*args, threads, progress=_WORKER_QUEUE)


class Executor:
    """Runs units of work in-process (one local worker), on spawned local processes, or on Ray
    (one task per unit), yielding results as they finish and passing what workers ``put`` on
    their progress queue to ``on_progress``. A unit is ``fn(*args, threads, progress=queue)``.

    ``threads``: compute threads per worker (default cores / workers; 1 a task on a Ray
    cluster, which schedules one task per CPU). Errors of the types in ``passthrough``
    raised inside a Ray task reach the caller as themselves. ``ray_address`` (else the
    RAY_ADDRESS environment variable) names a cluster to join; ``retries`` (None:
    DEFAULT_RAY_RETRIES): how often a lost Ray task runs again (see the module)."""

    def __init__(self, kind: str, workers: int, ray_address: str | None = None, threads: int | None = None,
                 passthrough: tuple[type[BaseException], ...] = (PixNavError,), retries: int | None = None):
        if kind not in ("local", "ray"):
            raise UsageError("--executor", f"must be local or ray, got {kind!r}")
        retries = DEFAULT_RAY_RETRIES if retries is None else retries
        if retries < 0:
            raise UsageError("--ray-retries", f"must be 0 or more, got {retries}")
        self.kind, self.workers, self.retries = kind, max(1, workers), retries
        self.threads = threads or threads_per_worker(self.workers)
        self.passthrough = passthrough
        self._pool = self._queue = None
        self._ray = None
        self._started_ray = False
        if kind == "ray":
            try:
                import ray
            except ImportError:
                raise UsageError("--executor", "ray needs Ray: pip install '.[ray]'") from None
            ray_address = ray_address or os.environ.get("RAY_ADDRESS") or None
            if ray_address and threads is None:
                self.threads = 1  # a cluster schedules one task per CPU it has
            if not ray.is_initialized():
                kw = {"address": ray_address} if ray_address else {"num_cpus": self.workers * self.threads}
                # ray.init installs a SIGTERM handler of its own (sys.exit(15)): the command's
                # (``interrupts.sigterm_as_interrupt``: exit 143, work unwound as on Ctrl-C) is put back
                on_term = signal.getsignal(signal.SIGTERM)
                try:
                    ray.init(include_dashboard=False, log_to_driver=False, logging_level="ERROR", **kw)
                except (ConnectionError, RuntimeError, ValueError) as e:
                    raise UsageError("--ray-address", f"{ray_address}: cannot connect to Ray ({one_line(e)})") from None
                finally:
                    if on_term is not None and threading.current_thread() is threading.main_thread():
                        signal.signal(signal.SIGTERM, on_term)
                self._started_ray = True
            self._ray = ray

    def map(self, fn, arglists: list[tuple], on_progress=None):
        """Yield (position, fn(*args, threads, progress=...)) for each args, in completion order."""
        if not arglists:
            return
        if self.kind == "ray":
            yield from self._map_ray(fn, arglists, on_progress)
        elif self.workers == 1:
            sink = _Callback(on_progress) if on_progress else None
            for i, a in enumerate(arglists):
                yield i, fn(*a, self.threads, progress=sink)
        else:
            yield from self._map_pool(fn, arglists, on_progress)

    def _drain(self, on_progress) -> None:
        import queue as queue_mod

        while True:
            try:
                n = self._queue.get_nowait()
            except queue_mod.Empty:
                return
            if on_progress:
                on_progress(n)

    def _map_pool(self, fn, arglists, on_progress):
        import concurrent.futures as cf
        import multiprocessing as mp

        if self._pool is None:
            ctx = mp.get_context("spawn")  # fork would copy Open3D / numba thread pools
            self._queue = ctx.Queue()
            self._pool = cf.ProcessPoolExecutor(self.workers, mp_context=ctx, initializer=_init_worker,
                                                initargs=(self.threads, self._queue))
        futs = {self._pool.submit(_pool_task, fn, a, self.threads): i for i, a in enumerate(arglists)}
        pending = set(futs)
        try:
            while pending:
                done, pending = cf.wait(pending, timeout=POLL_SECONDS, return_when=cf.FIRST_COMPLETED)
                self._drain(on_progress)
                for f in sorted(done, key=futs.get):
                    yield futs[f], f.result()
        finally:
            for f in pending:
                f.cancel()
            if any(not f.done() for f in pending):
                self._stop_pool()

    def _stop_pool(self) -> None:
        """Stop the pool's workers now, abandoning the units they run: the caller stopped taking
        results (an error, Ctrl-C, SIGTERM), and nobody would take theirs. A unit writes under a
        temporary name until it is complete (``fileio``), so what it leaves is a temporary file
        the next run removes. The next ``map`` starts a fresh pool."""
        pool, self._pool = self._pool, None
        if pool is None:
            return
        if hasattr(pool, "terminate_workers"):  # Python 3.14
            pool.terminate_workers()
        else:
            for p in list((getattr(pool, "_processes", None) or {}).values()):
                p.terminate()
        pool.shutdown(wait=True, cancel_futures=True)
        if self._queue is not None:
            self._queue.close()
            self._queue = None

    def _progress_queue(self):
        """A Ray queue for workers' progress, on this process's node: it survives the loss of
        any other node (a queue placed on a lost node would fail every task that reports)."""
        from ray.util.queue import Queue
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        here = NodeAffinitySchedulingStrategy(self._ray.get_runtime_context().get_node_id(), soft=False)
        return Queue(actor_options={"num_cpus": 0, "scheduling_strategy": here})

    def _map_ray(self, fn, arglists, on_progress):
        ray = self._ray
        q = self._progress_queue() if on_progress else None
        remote = ray.remote(num_cpus=self.threads, max_retries=self.retries,
                            retry_exceptions=[ray.exceptions.RayActorError])(fn)
        refs = {remote.remote(*a, self.threads, progress=q): i for i, a in enumerate(arglists)}
        pending = list(refs)
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1, timeout=POLL_SECONDS)
                if q is not None:
                    while not q.empty():
                        on_progress(q.get_nowait())
                for r in done:
                    yield refs[r], self._result(r)
        finally:
            for r in pending:
                ray.cancel(r)
            if q is not None:
                q.shutdown()

    def _result(self, ref):
        """One task's result; its error as itself (``passthrough``) or as one WorkerError line."""
        ray = self._ray
        try:
            return ray.get(ref)
        except ray.exceptions.RayTaskError as e:
            cause = e.as_instanceof_cause()
            if isinstance(cause, self.passthrough):
                raise cause from None
            raise WorkerError(f"a Ray task failed: {str(cause).splitlines()[-1]}") from None
        except ray.exceptions.RayError as e:  # its worker or node lost more often than retries allow
            lines = str(e).strip().splitlines()
            said = lines[0].split(". ")[0].rstrip(".") if lines else ""  # Ray's paragraph: its first sentence
            raise WorkerError(f"a Ray task failed after {self.retries} retries: {type(e).__name__}"
                              + (f": {said}" if said else "")) from None

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        if self._queue is not None:
            self._queue.close()
            self._queue = None
        if self._started_ray:
            self._ray.shutdown()
            self._started_ray = False
