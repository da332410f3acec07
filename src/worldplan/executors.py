"""Executors: the same seeded tasks on local worker processes or on a Ray cluster.

A job is a module-level function ``fn`` and a list of :class:`Task` (the arguments plus a label
for messages). Workers (local processes, or Ray actors) are started once for a whole job by
``executor.workers(setup, setup_args)``: each runs ``setup(*setup_args)`` once, e.g. to build
the game and load the models into worker-global state, so models travel to a worker once, never
once per task, and a tuning run keeps its workers over all its evaluations. ``pool.map(fn,
tasks)`` then yields one :class:`Outcome` per task in completion order; the caller writes the
results (manifest, ``trials.jsonl``), so the files are the same whichever executor ran the
tasks. Tasks must be seeded by their arguments alone (never by which worker runs them): then the
same command gives the same results on any executor and any number of workers.

Failures. A task that raises is run again up to ``retries`` times, then reported in its
:class:`Outcome` while the other tasks go on. A worker that dies (killed, out of memory,
segfault) takes its task with it. On Ray the task is known and runs again on a fresh actor.
Locally a dead process breaks the whole pool, so every task then in flight is run again alone
on a pool of one worker, which pins the death on the task that caused it. Either way a task
that kills its worker more than ``retries`` times is reported too.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import sys
import threading
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from worldplan.config import ConfigError, ExecutorConfig

Log = Callable[[str], None]


@dataclass(frozen=True)
class Task:
    args: tuple
    label: str  # names the task in messages, e.g. "episode 3 (seed 1003, expert, start corner)"


@dataclass
class Outcome:
    task: Task
    index: int  # position of the task in the list given to map
    result: Any = None
    error: str | None = None  # why the task failed after all its attempts; None on success
    attempts: int = 1

    @property
    def ok(self) -> bool:
        return self.error is None


def limit_threads(threads: int) -> None:
    """Bound a worker's torch compute threads (its intra-op pool, which also runs its BLAS calls)."""
    import torch

    torch.set_num_threads(threads)


@contextmanager
def threads_limited(threads: int) -> Iterator[None]:
    """:func:`limit_threads` for a block of this process, then the thread count it had before."""
    import torch

    before = torch.get_num_threads()
    limit_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)


# ---------------------------------------------------------------------------------------------- local


_started: Any = None  # worker side: queue on which a worker announces (pid, task index) before a task


def _die_with_parent(parent_pid: int) -> None:
    """Linux: have the kernel kill this worker if the parent dies (even by SIGKILL); if it died
    already, before this worker got here, exit now."""
    if sys.platform.startswith("linux"):
        import ctypes

        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    if os.getppid() != parent_pid:
        os._exit(1)


def _local_init(parent_pid: int, started: Any, threads: int, setup: Callable | None, setup_args: tuple) -> None:
    global _started
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole process group: the parent stops us
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})  # blocked since the spawn: now ignored
    _die_with_parent(parent_pid)
    _started = started
    limit_threads(threads)
    if setup is not None:
        setup(*setup_args)


def _announce_and_run(fn: Callable, index: int, args: tuple) -> Any:
    """Tell the parent this worker now runs task ``index`` (so a death can be pinned on it)."""
    _started.put((os.getpid(), index))
    return fn(*args)


def _terminate(pool: ProcessPoolExecutor) -> None:
    """Stop a pool's worker processes now (they ignore Ctrl-C; its tasks are lost, as a cancel asks)."""
    for process in list((pool._processes or {}).values()):  # noqa: SLF001 - no public way to reach them
        process.terminate()


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextmanager
def _children_ignore_ctrl_c() -> Iterator[None]:
    """Workers started inside (a submit spawns them) begin with Ctrl-C blocked, a mask their exec
    inherits, until their initializer ignores it: one pressed while they import cannot end them in
    a traceback (the parent stops them). In the parent it is only held back: a Ctrl-C pressed
    meanwhile arrives as soon as the submits are made."""
    block = _main_thread() and hasattr(signal, "pthread_sigmask")
    if block:
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        if block:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def _drain(queue: Any) -> set[int]:
    indices = set()
    while not queue.empty():
        indices.add(queue.get()[1])
    return indices


class LocalPool:
    """Worker processes on this machine (spawned, so nothing is shared by accident)."""

    def __init__(self, workers: int, retries: int, threads: int, setup: Callable | None, setup_args: tuple,
                 log: Log):
        self.workers, self.retries, self.threads, self.log = workers, retries, threads, log
        self.setup, self.setup_args = setup, setup_args
        self._ctx = mp.get_context("spawn")
        self._pool: ProcessPoolExecutor | None = None
        self._started: Any = None

    def _open(self, workers: int) -> tuple[ProcessPoolExecutor, Any]:
        started = self._ctx.SimpleQueue()
        pool = ProcessPoolExecutor(workers, mp_context=self._ctx, initializer=_local_init,
                                   initargs=(os.getpid(), started, self.threads, self.setup, self.setup_args))
        return pool, started

    def close(self, cancel: bool = False) -> None:
        """Shut the workers down: after their tasks, or with ``cancel`` at once (they ignore Ctrl-C,
        so they are terminated, and a second Ctrl-C meanwhile cannot leave them running)."""
        if self._pool is None:
            return
        if cancel:
            previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if _main_thread() else None
            try:
                _terminate(self._pool)
                self._pool.shutdown(wait=False, cancel_futures=True)  # as before: never wait on a stopped pool
            finally:
                if previous is not None:
                    signal.signal(signal.SIGINT, previous)
        else:
            self._pool.shutdown(wait=True)
        self._pool = None

    def map(self, fn: Callable, tasks: Sequence[Task]) -> Iterator[Outcome]:
        attempts = [0] * len(tasks)
        todo = list(range(len(tasks)))
        suspects: deque[int] = deque()  # in flight when a worker died: each runs again alone
        try:
            yield from self._map(fn, tasks, attempts, todo, suspects)
        except (KeyboardInterrupt, GeneratorExit):
            self.close(cancel=True)
            raise

    def _map(self, fn: Callable, tasks: Sequence[Task], attempts: list[int], todo: list[int],
             suspects: deque[int]) -> Iterator[Outcome]:
        while todo or suspects:
            if todo:
                if self._pool is None:
                    self._pool, self._started = self._open(self.workers)
                batch, todo = todo, []
                broken, lost, unstarted = yield from self._run(self._pool, self._started, fn, tasks, batch,
                                                               attempts)
                if broken:
                    self.close(cancel=True)
                if lost:
                    self.log(f"a worker process died while running {', '.join(tasks[i].label for i in lost)}; "
                             f"running {'them' if len(lost) > 1 else 'it'} again one at a time")
                suspects.extend(lost)
                todo = unstarted
            else:
                index = suspects.popleft()
                pool, started = self._open(1)
                try:
                    _, lost, _ = yield from self._run(pool, started, fn, tasks, [index], attempts)
                except (KeyboardInterrupt, GeneratorExit):
                    _terminate(pool)  # its worker ignores Ctrl-C: stop it rather than wait for its episode
                    raise
                finally:
                    pool.shutdown(wait=True, cancel_futures=True)
                if lost:
                    attempts[index] += 1
                    message = (f"worker process died while running {tasks[index].label}, alone, "
                               f"{attempts[index]} time(s)")
                    if attempts[index] > self.retries:
                        self.log(f"{message}; giving up on it")
                        yield Outcome(tasks[index], index, error=message, attempts=attempts[index])
                    else:
                        suspects.appendleft(index)

    def _run(self, pool: ProcessPoolExecutor, started: Any, fn: Callable, tasks: Sequence[Task], batch: list[int],
             attempts: list[int]):
        """Run ``batch`` on ``pool``, yielding outcomes; returns (whether a worker died, the tasks in
        flight then, the tasks not started then). Tasks that raise are resubmitted while attempts
        remain."""
        with _children_ignore_ctrl_c():
            futures: dict[Future, int] = {pool.submit(_announce_and_run, fn, i, tasks[i].args): i for i in batch}
        settled: set[int] = set()  # finished, or failed for good
        seen_started: set[int] = set()
        broken = False
        pending = set(futures)
        while pending:
            done, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
            seen_started |= _drain(started)  # keeps the pipe from filling up
            for future in done:
                index, error = futures.pop(future), future.exception()
                if isinstance(error, BrokenProcessPool):
                    broken = True
                    continue
                if error is None:
                    settled.add(index)
                    yield Outcome(tasks[index], index, result=future.result(), attempts=attempts[index] + 1)
                    continue
                attempts[index] += 1
                message = f"{type(error).__name__}: {error}"
                if attempts[index] > self.retries:
                    settled.add(index)  # reported, not run again
                    self.log(f"{tasks[index].label} failed: {message}")
                    yield Outcome(tasks[index], index, error=message, attempts=attempts[index])
                elif not broken:  # (on a broken pool it runs again with the unsettled ones)
                    self.log(f"{tasks[index].label} failed ({message}); trying again")
                    try:
                        with _children_ignore_ctrl_c():
                            retry = pool.submit(_announce_and_run, fn, index, tasks[index].args)
                    except BrokenProcessPool:
                        broken = True
                        continue
                    futures[retry] = index
                    pending.add(retry)
        if not broken:
            return False, [], []
        seen_started |= _drain(started)
        unsettled = [i for i in batch if i not in settled]
        lost = [i for i in unsettled if i in seen_started]
        if not lost:  # the workers died before running anything: starting them up fails
            message = "worker processes died while starting up (the worker setup failed or was killed)"
            self.log(message)
            for i in unsettled:
                yield Outcome(tasks[i], i, error=message, attempts=attempts[i] + 1)
            return True, [], []
        return True, lost, [i for i in unsettled if i not in seen_started]


# ---------------------------------------------------------------------------------------------- Ray


def _ray():
    try:
        import ray
    except ImportError:
        raise ConfigError("executor.name is 'ray' but Ray is not installed: pip install -e '.[ray]', or use "
                          "--executor local") from None
    return ray


def init_ray(address: str = "", **options) -> None:
    """Join the Ray cluster at ``address`` (or ``RAY_ADDRESS``), else start a local one whose workers
    run at the ordinary priority: Ray starts them at nice 15, and beside any other busy process (a
    training run, a second test process) they starved, a 3-episode tiny collection on 2 busy cores
    taking 96 s against 6 s at nice 0. ``options`` go to ``ray.init`` (e.g. ``num_cpus``)."""
    ray = _ray()
    if address or os.environ.get("RAY_ADDRESS"):
        ray.init(address=address or None, include_dashboard=False, log_to_driver=False, **options)
    else:
        ray.init(include_dashboard=False, log_to_driver=False, _system_config={"worker_niceness": 0}, **options)


class _Actor:
    """A Ray worker: runs the setup once, then tasks one at a time."""

    def __init__(self, threads: int, setup: Callable | None, setup_args: tuple):
        limit_threads(threads)
        if setup is not None:
            setup(*setup_args)

    def run(self, fn: Callable, args: tuple) -> Any:
        return fn(*args)


class RayPool:
    """Ray actors, one CPU each; each runs one task at a time, so a death is pinned on its task."""

    def __init__(self, workers: int, retries: int, threads: int, setup: Callable | None, setup_args: tuple,
                 address: str, log: Log):
        ray = self.ray = _ray()
        if not ray.is_initialized():
            init_ray(address)
        self.workers, self.retries, self.threads, self.log = workers, retries, threads, log
        self._actor_class = ray.remote(num_cpus=1, max_restarts=0, max_task_retries=0)(_Actor)
        self._setup = (setup, ray.put(setup_args))  # sent to the object store once, fetched once per actor
        self._idle: list[Any] = []
        self._all: list[Any] = []

    def _new_actor(self) -> Any:
        actor = self._actor_class.remote(self.threads, self._setup[0], self._setup[1])
        self._all.append(actor)
        return actor

    def close(self, cancel: bool = False) -> None:
        for actor in self._all:
            self.ray.kill(actor)
        self._all, self._idle = [], []

    def map(self, fn: Callable, tasks: Sequence[Task]) -> Iterator[Outcome]:
        ray = self.ray
        while len(self._all) < self.workers:
            self._idle.append(self._new_actor())
        attempts = [0] * len(tasks)
        todo = deque(range(len(tasks)))
        pending: dict[Any, tuple[Any, int]] = {}
        try:
            while todo or pending:
                while todo and self._idle:
                    actor, index = self._idle.pop(), todo.popleft()
                    pending[actor.run.remote(fn, tasks[index].args)] = (actor, index)
                [ready], _ = ray.wait(list(pending), num_returns=1)
                actor, index = pending.pop(ready)
                try:
                    result = ray.get(ready)
                except ray.exceptions.RayActorError as err:  # the actor died, or its setup raised
                    self._all.remove(actor)
                    self._idle.append(self._new_actor())
                    message = f"worker died while running {tasks[index].label} ({type(err).__name__})"
                except ray.exceptions.RayTaskError as err:
                    self._idle.append(actor)
                    cause = err.cause if getattr(err, "cause", None) is not None else err
                    message = f"{tasks[index].label} failed: {type(cause).__name__}: {cause}"
                else:
                    self._idle.append(actor)
                    yield Outcome(tasks[index], index, result=result, attempts=attempts[index] + 1)
                    continue
                attempts[index] += 1
                if attempts[index] <= self.retries:
                    self.log(f"{message}; trying again")
                    todo.appendleft(index)
                else:
                    self.log(f"{message}; giving up on it after {attempts[index]} attempt(s)")
                    yield Outcome(tasks[index], index, error=message, attempts=attempts[index])
        except (KeyboardInterrupt, GeneratorExit):
            for ref in pending:
                ray.cancel(ref, force=True)
            self.close()
            raise


# ---------------------------------------------------------------------------------------------- choice


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity where the OS tells it, as in a container
    given a few of a machine's cores), else the machine's."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def check_local_workers(cfg: ExecutorConfig, workers: int, key: str, cores: int | None = None) -> None:
    """Refuse more local workers (times ``executor.threads``) than this machine has cores, before any
    start: each holds the game and the models (about 0.4 GB) and beyond the cores each only runs
    slower. Two workers are always allowed (the default, on any machine); a Ray cluster has its own
    cores. Raises ConfigError naming ``key``."""
    cores = cores or usable_cores()
    if cfg.name == "local" and workers * cfg.threads > max(2, cores):
        raise ConfigError(f"{key} = {workers} with executor.threads = {cfg.threads} asks for {workers * cfg.threads} "
                          f"cores and about {0.4 * workers:.1f} GB; this machine has {cores} cores: use {key} <= "
                          f"{max(2, cores) // cfg.threads}, or executor.name = 'ray' for a cluster")


@contextmanager
def worker_pool(cfg: ExecutorConfig, workers: int, setup: Callable | None = None, setup_args: tuple = (),
                log: Log = print, key: str = "workers") -> Iterator[LocalPool | RayPool]:
    """``workers`` workers of the executor ``cfg.name`` ('local' or 'ray'), each set up once; more
    local workers than cores are refused (:func:`check_local_workers`, ``key`` names the setting)."""
    if workers < 1:
        raise ValueError(f"need at least one worker, got {workers}")
    check_local_workers(cfg, workers, key)
    if cfg.name == "ray":
        pool: LocalPool | RayPool = RayPool(workers, cfg.retries, cfg.threads, setup, setup_args, cfg.address, log)
    else:
        pool = LocalPool(workers, cfg.retries, cfg.threads, setup, setup_args, log)
    try:
        yield pool
    except BaseException:
        pool.close(cancel=True)
        raise
    pool.close()
