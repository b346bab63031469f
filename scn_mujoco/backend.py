"""Back ends that run a list of idempotent tasks: a local process pool, or Ray.

A *task* is an argument of a module-level function ``fn(task) -> result`` that depends on its
argument alone (a dataset chunk, a study scenario): running it twice gives the same result, so a
back end may rerun a task whose worker died, and results are the same whichever back end or
number of workers runs them. The driver (the caller of :meth:`Backend.run`) receives each
task's result exactly once and is the only one to write shared outputs.

* ``local`` (the default): ``multiprocessing`` with the ``spawn`` start method (fresh
  interpreters: no MuJoCo or OpenGL state inherited through fork); one worker runs the tasks in
  this process. Its per-task overhead is far lower than Ray's on one machine.
* ``ray``: one Ray task per task (``num_cpus=1``, ``max_retries``: a task whose worker process
  dies is rerun by Ray; exceptions raised by the task itself are not retried but re-raised here).
  Without an address a private Ray instance is started on this machine with ``workers`` CPUs,
  bound to the loopback address only and without dashboard or usage reporting, and shut down on
  :meth:`Backend.close`; with an address (``auto``, ``HOST:PORT``) the running cluster is used and
  left running. At most ``2 x CPUs`` tasks are in flight, so results never pile up in the object
  store.

Both back ends call ``worker_init()`` once per worker process before its first task (for
instance to set torch's thread count), and in this process for the in-process path.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import functools
import itertools
import logging
import multiprocessing as mp
import os
import re
import signal
import socket
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from typing import Any, TypeVar

from scn_mujoco.errors import ConfigError, ScnError

T = TypeVar("T")
R = TypeVar("R")

#: Back-end names accepted by ``--backend``.
BACKENDS = ("local", "ray")
#: Times Ray reruns a task whose worker process died (Ray's own default is 3 as well).
DEFAULT_MAX_RETRIES = 3
#: Set before ``import ray`` when this module starts a private instance: Ray then binds every
#: server to the loopback address (it otherwise resolves 127.0.0.1 to the machine's address and
#: listens on all interfaces) and sends no usage statistics.
_LOCAL_RAY_ENV = {"RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0", "RAY_USAGE_STATS_ENABLED": "0"}


class RemoteTraceback(Exception):
    """A worker's traceback as text (``tb``), the cause of its exception re-raised here: what
    ``concurrent.futures`` attaches for the local pool, so the CLI names the place either way."""

    def __init__(self, tb: str) -> None:
        super().__init__(tb)
        self.tb = tb


class BackendError(ScnError, RuntimeError):
    """A back end cannot start (Ray missing or unreachable) or lost a task for good."""


@dataclasses.dataclass(frozen=True)
class BackendSpec:
    """Which back end runs the tasks and how (the ``--backend``/``--workers`` options).

    Attributes:
        name: ``local`` or ``ray``.
        workers: local: worker processes (1 = in this process; None = CPU cores). ray without
            an address: CPUs of the private instance (None = CPU cores); with an address: unused
            (the cluster's CPUs decide).
        ray_address: None = start a private local Ray instance; ``auto`` or ``HOST:PORT`` = join
            a running cluster.
        max_retries: Ray reruns of a task whose worker process died.
    """

    name: str = "local"
    workers: int | None = None
    ray_address: str | None = None
    max_retries: int = DEFAULT_MAX_RETRIES

    def validate(self) -> None:
        """Raise ConfigError on an unknown back end, workers < 1 or max_retries < 0."""
        if self.name not in BACKENDS:
            raise ConfigError(f"unknown backend {self.name!r}; choose one of: "
                              f"{', '.join(BACKENDS)}")
        if self.workers is not None and self.workers < 1:
            raise ConfigError(f"--workers must be positive, got {self.workers}")
        if self.max_retries < 0:
            raise ConfigError(f"max retries must be >= 0, got {self.max_retries}")
        if self.ray_address is not None and self.name != "ray":
            raise ConfigError("--ray-address needs --backend ray")
        if self.ray_address is not None and not self.ray_address.strip():
            raise ConfigError("--ray-address is empty (use auto or HOST:PORT)")

    def preflight(self) -> None:
        """:meth:`validate`, and for ``ray`` check that Ray imports (before any output exists).

        Raises:
            ConfigError: bad options. BackendError: Ray is not installed.
        """
        self.validate()
        if self.name == "ray":
            import_ray(local=self.ray_address is None)
            if self.ray_address is not None:
                check_reachable(self.ray_address)
                probe_ray(self.ray_address)

    def resolved_workers(self) -> int:
        """``workers``, or the number of CPU cores when None."""
        return self.workers if self.workers is not None else (os.cpu_count() or 1)


class Backend:
    """Runs ``fn`` over tasks; use as a context manager (``close`` ends workers it started)."""

    name = "base"

    def run(self, fn: Callable[[T], R], tasks: Sequence[T], *, ordered: bool = True
            ) -> Iterator[R]:
        """Yield ``fn(task)`` for every task, each exactly once.

        Args:
            fn: a module-level function (workers import it by name).
            tasks: picklable arguments.
            ordered: yield in task order (else in completion order).

        Raises:
            ScnError: re-raised from a task (its type kept). BackendError: a task lost for good.
        """
        raise NotImplementedError

    def close(self) -> None:
        """Release what this back end started (idempotent)."""

    def __enter__(self) -> Backend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _noop() -> None:
    pass


class LocalBackend(Backend):
    """A ``spawn`` process pool of ``workers`` processes (1: in this process)."""

    name = "local"

    def __init__(self, workers: int, worker_init: Callable[[], None] | None = None) -> None:
        if workers < 1:
            raise ConfigError(f"workers must be positive, got {workers}")
        self.workers = workers
        self.worker_init = worker_init or _noop

    def run(self, fn: Callable[[T], R], tasks: Sequence[T], *, ordered: bool = True
            ) -> Iterator[R]:
        tasks = list(tasks)
        procs = min(self.workers, len(tasks))
        if procs <= 1:
            self.worker_init()
            yield from map(fn, tasks)
            return
        yield from process_map(fn, tasks, procs, initializer=self.worker_init, ordered=ordered)


def process_map(fn: Callable[[T], R], tasks: Sequence[T], procs: int, *,
                initializer: Callable[[], None] | None = None, ordered: bool = True
                ) -> Iterator[R]:
    """``fn`` over ``tasks`` in ``procs`` ``spawn`` processes: results in task order, or in
    completion order without ``ordered``.

    * A worker that dies (a signal such as the out-of-memory killer's, ``os._exit`` in a
      plug-in) raises :class:`BackendError` here: ``multiprocessing.Pool`` replaced the worker
      and waited forever for the task it had lost.
    * At most ``2 x procs`` tasks are in flight, and a result is let go once yielded: the
      memory holds a few results, not every one (dataset chunks are megabytes each).
    * On any early exit (an error, Ctrl-C, the consumer stopping) the workers are stopped at
      once rather than left to finish their tasks.
    """
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    executor = ProcessPoolExecutor(procs, mp_context=mp.get_context("spawn"),
                                   initializer=functools.partial(_worker_start, os.getpid(),
                                                                 initializer))
    todo = iter(tasks)
    window = 2 * max(int(procs), 1)
    finished = False
    try:
        if ordered:
            inflight = collections.deque(executor.submit(fn, t)
                                         for t in itertools.islice(todo, window))
            while inflight:
                result = inflight.popleft().result()
                for t in itertools.islice(todo, 1):  # (before the yield: workers stay busy)
                    inflight.append(executor.submit(fn, t))
                yield result
                del result
        else:
            order = itertools.count()
            pending = {executor.submit(fn, t): next(order) for t in itertools.islice(todo, window)}
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in sorted(done, key=pending.__getitem__):
                    del pending[future]
                    result = future.result()
                    for t in itertools.islice(todo, 1):
                        pending[executor.submit(fn, t)] = next(order)
                    yield result
                    del result
        finished = True
    except BrokenProcessPool as exc:
        raise BackendError(_broken_pool_message(executor, exc)) from None
    finally:
        if finished:
            executor.shutdown(wait=True)
        else:
            _stop_now(executor)


def _worker_start(parent: int, initializer: Callable[[], None] | None) -> None:
    """A pool worker's start: end with this process's parent (Linux: ``PR_SET_PDEATHSIG``), so a
    parent killed outright (SIGKILL, the out-of-memory killer) leaves no workers waiting for
    tasks for ever; then the pool's own initializer."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGTERM, 0, 0, 0)  # PR_SET_PDEATHSIG = 1
        except (OSError, AttributeError):  # (no prctl: the workers outlive a killed parent)
            pass
        if os.getppid() != parent:  # the parent died before the call
            os._exit(1)
    if initializer is not None:
        initializer()


def _broken_pool_message(executor: Any, exc: BaseException) -> str:
    """What broke a pool: a worker that died (its exit code or signal), or a result or an
    exception that could not be passed back from a worker (the reason, from its traceback)."""
    processes = list((getattr(executor, "_processes", None) or {}).values())
    for process in processes:  # (the pool is stopping them: their exit codes come in)
        process.join(timeout=5.0)
    codes = [p.exitcode for p in processes
             if p.exitcode not in (None, 0, -15)]  # (-15: the pool's own terminate of the rest)
    if codes:
        how = ", ".join(f"killed by signal {-c}" if c < 0 else f"exit code {c}"
                        for c in dict.fromkeys(codes))
        return (f"a worker process died while running a task ({how}: a signal such as the"
                " out-of-memory killer's, or os._exit); what finished is kept: run evaluate or"
                " sweep again, or dataset generate with --resume, to go on")
    remote = getattr(exc.__cause__, "tb", None)
    lines = [line.strip() for line in (remote or "").splitlines()
             if line.strip().strip("'\"")]  # (the traceback comes between triple quotes)
    reason = f": {lines[-1]}" if lines else ""
    return (f"a worker's result or exception could not be passed back to this process{reason}"
            " (an exception class of a plug-in must be constructible from its message to cross"
            " processes; run with --workers 1 to see it)")


def _stop_now(executor: Any) -> None:
    """Stop ``executor``'s workers without waiting for their tasks. A worker killed while it
    sent a large result leaves the pool's result reader waiting for the rest, which this
    process's copy of the pipe's writing end would keep open for ever: it is closed once the
    workers are gone, so the reader sees the pipe's end and the pool shuts down."""
    processes = list((getattr(executor, "_processes", None) or {}).values())
    for process in processes:
        if process.is_alive():
            process.terminate()
    for process in processes:
        process.join(timeout=10.0)
    writer = getattr(getattr(executor, "_result_queue", None), "_writer", None)
    if writer is not None:
        with contextlib.suppress(OSError):
            writer.close()
    executor.shutdown(wait=True, cancel_futures=True)


_WORKER_READY: set[str] = set()  # worker_init functions already run in this process


def _ray_call(fn: Callable[[Any], Any], worker_init: Callable[[], None], task: Any) -> Any:
    """Body of every Ray task: ``worker_init()`` once per process, then ``fn(task)``."""
    key = f"{getattr(worker_init, '__module__', '')}.{getattr(worker_init, '__qualname__', '')}"
    if key not in _WORKER_READY:
        worker_init()
        _WORKER_READY.add(key)
    return fn(task)


def check_reachable(address: str, timeout: float = 10.0) -> None:
    """Raise BackendError unless ``HOST:PORT`` accepts a TCP connection within ``timeout`` [s].

    (Ray itself retries an unreachable address for minutes.) ``auto`` and other forms are left
    to Ray, which refuses them at once when it finds no cluster.
    """
    match = re.fullmatch(r"\[?([^\[\]]+?)\]?:(\d{1,5})", address.strip())
    if match is None:
        return
    host, port = match.group(1), int(match.group(2))
    try:
        with socket.create_connection((host, port), timeout=timeout):
            pass
    except OSError as exc:
        raise BackendError(f"cannot reach Ray at {address} ({exc.strerror or exc}); start it "
                           "with `ray start --head` or check --ray-address") from None


#: Seconds :func:`probe_ray` waits for a cluster to answer (joining a healthy one takes a few).
RAY_PROBE_TIMEOUT_S = 45.0

#: Addresses :func:`probe_ray` found a cluster at in this process.
_PROBED: set[str] = set()

_PROBE = ("import sys, logging, ray\n"
          "ray.init(address=sys.argv[1], include_dashboard=False, log_to_driver=False,"
          " logging_level=logging.ERROR)\n"
          "ray.shutdown()\n")


def probe_ray(address: str, timeout: float | None = None) -> None:
    """Join the cluster at ``address`` once in a child process, and leave; raise unless it worked.

    An address where something other than Ray listens makes ``ray.init`` retry for many
    minutes (ignoring SIGTERM) and print a log line per retry; the child is killed after
    ``timeout`` [s] (default :data:`RAY_PROBE_TIMEOUT_S`) and its output is reduced to the
    exception's one line. Run before any output exists, so a bad address writes nothing.

    Raises:
        BackendError: no Ray cluster answered at ``address``.
    """
    import subprocess

    if address in _PROBED:  # once per process (a sweep's cells share one address)
        return
    timeout = RAY_PROBE_TIMEOUT_S if timeout is None else timeout
    try:
        proc = subprocess.run([sys.executable, "-c", _PROBE, address], capture_output=True,
                              text=True, timeout=timeout, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        raise BackendError(f"no Ray cluster answered at {address} within {timeout:.0f} s (is "
                           "it a Ray head's GCS port? start one with `ray start --head`)") from None
    if proc.returncode != 0:
        lines = [ln.strip() for ln in proc.stderr.splitlines()
                 if re.match(r"\w+(\.\w+)*(Error|Exception)\b", ln.strip())]
        why = lines[-1] if lines else f"exit status {proc.returncode}"
        raise BackendError(f"cannot join Ray at {address}: {why}")
    _PROBED.add(address)


def import_ray(*, local: bool) -> Any:
    """Import ray (a private local instance: bound to loopback, no usage statistics).

    Raises:
        BackendError: ray is not installed.
    """
    if local and "ray" not in sys.modules:
        for key, value in _LOCAL_RAY_ENV.items():
            os.environ.setdefault(key, value)
    try:
        import ray
    except ImportError as exc:
        raise BackendError(f"--backend ray needs Ray ({exc}); install the extra: "
                           "pip install 'scn-mujoco[ray]'") from None
    if local:
        # ray read the switch at its import; an earlier import (before this module set it) is
        # switched here so that the private instance still binds to the loopback address only.
        from ray._private import ray_constants

        ray_constants.ENABLE_RAY_CLUSTER = False
    return ray


class RayBackend(Backend):
    """Ray tasks on a private local instance or on a running cluster (see the module doc)."""

    name = "ray"

    def __init__(self, workers: int | None = None, address: str | None = None, *,
                 max_retries: int = DEFAULT_MAX_RETRIES,
                 worker_init: Callable[[], None] | None = None) -> None:
        self.address = address
        self.max_retries = max_retries
        self.worker_init = worker_init or _noop
        self._ray = import_ray(local=address is None)
        self._owns = False
        if not self._ray.is_initialized():
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                                      "logging_level": logging.WARNING}
            if address is None:
                kwargs["num_cpus"] = workers if workers is not None else (os.cpu_count() or 1)
            else:
                check_reachable(address)
            # ray.init installs a SIGTERM handler (sys.exit(15)) that stays after shutdown: the
            # command's own (scn_mujoco.cli: stop as Ctrl-C does) is put back
            main = threading.current_thread() is threading.main_thread()
            previous = signal.getsignal(signal.SIGTERM) if main else None
            try:
                # "local": a new instance even when RAY_ADDRESS or a `ray start` is around.
                self._ray.init(address=address or "local", **kwargs)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                where = f"at {address}" if address else "locally"
                first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
                raise BackendError(f"cannot start or reach Ray {where}: {first}") from None
            finally:
                if main and previous is not None:
                    signal.signal(signal.SIGTERM, previous)
            self._owns = True
        self._remote = self._ray.remote(num_cpus=1, max_retries=max_retries,
                                        retry_exceptions=False)(_ray_call)

    @property
    def cpus(self) -> int:
        """CPUs the Ray cluster offers (>= 1)."""
        return max(1, int(self._ray.cluster_resources().get("CPU", 1)))

    def run(self, fn: Callable[[T], R], tasks: Sequence[T], *, ordered: bool = True
            ) -> Iterator[R]:
        ray = self._ray
        tasks = list(tasks)
        window = 2 * self.cpus
        fn_ref = ray.put(fn)
        init_ref = ray.put(self.worker_init)
        pending: dict[Any, int] = {}
        done: dict[int, Any] = {}
        submitted = emitted = 0
        try:
            while emitted < len(tasks):
                while submitted < len(tasks) and len(pending) < window:
                    ref = self._remote.remote(fn_ref, init_ref, tasks[submitted])
                    pending[ref] = submitted
                    submitted += 1
                ready, _ = ray.wait(list(pending), num_returns=1)
                for ref in ready:
                    index = pending.pop(ref)
                    result = self._get(ref, index)
                    if not ordered:
                        emitted += 1
                        yield result
                    else:
                        done[index] = result
                while ordered and emitted in done:
                    yield done.pop(emitted)
                    emitted += 1
        finally:
            for ref in pending:  # an abandoned run (error, generator closed): stop its tasks
                ray.cancel(ref, force=True)

    def _get(self, ref: Any, index: int) -> Any:
        ray = self._ray
        try:
            return ray.get(ref)
        except ray.exceptions.RayTaskError as exc:
            cause = getattr(exc, "cause", None)
            if isinstance(cause, ScnError):
                raise cause from None
            if isinstance(cause, Exception):  # the worker's own exception, with its traceback
                text = getattr(exc, "traceback_str", None) or str(exc)  # (Ray's text holds
                raise cause.with_traceback(None) from RemoteTraceback(text)  # the frames)
            raise BackendError(f"task {index} failed in a Ray worker: "
                               f"{type(cause).__name__ if cause else 'error'}: {cause}") from None
        except (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError,
                ray.exceptions.ObjectLostError) as exc:
            first = str(exc).strip().splitlines()[0]
            raise BackendError(f"task {index} lost after {self.max_retries} retries: "
                               f"{first}") from None

    def close(self) -> None:
        if self._owns and self._ray.is_initialized():
            self._ray.shutdown()
        self._owns = False


def make_backend(spec: BackendSpec, worker_init: Callable[[], None] | None = None) -> Backend:
    """The back end ``spec`` names (validated; a Ray instance starts here when needed).

    Raises:
        ConfigError: bad options. BackendError: Ray missing or unreachable.
    """
    spec.validate()
    if spec.name == "ray":
        return RayBackend(spec.workers, spec.ray_address, max_retries=spec.max_retries,
                          worker_init=worker_init)
    return LocalBackend(spec.resolved_workers(), worker_init)


def add_backend_arguments(parser: Any, *, workers_help: str | None = None) -> None:
    """Add ``--backend``, ``--ray-address`` (and ``--workers`` unless the parser has it)."""
    parser.add_argument("--backend", choices=BACKENDS, default="local",
                        help="local process pool (default) or ray")
    parser.add_argument("--ray-address", default=None,
                        help="with --backend ray: a running cluster (auto, or HOST:PORT); "
                             "default: start a private Ray instance on this machine")
    if workers_help is not None:
        parser.add_argument("--workers", type=int, default=None, help=workers_help)


def spec_from_args(args: Any) -> BackendSpec:
    """The :class:`BackendSpec` of parsed ``--backend``, ``--ray-address``, ``--workers``."""
    return BackendSpec(name=getattr(args, "backend", "local") or "local",
                       workers=getattr(args, "workers", None),
                       ray_address=getattr(args, "ray_address", None))
