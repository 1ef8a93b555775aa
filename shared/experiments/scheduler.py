"""Running a comparison's jobs: a local process pool (the default) or Ray tasks on a cluster.

A job is plain data plus a module-level function (``job.run(job)``), so both
backends ship it the same way (pickled by reference) and a job computes the
same thing wherever it runs: one torch thread, ``OMP_NUM_THREADS=1``, its own
seeds. Jobs keep their state on disk (run directories, cached evaluations),
which is what makes a sweep resumable on either backend: the next ``arl
compare`` plans only the jobs whose outputs are missing.

* ``local``: ``workers`` spawned processes (one: a thread in this process),
  longest job first. A worker dies with the process that spawned it (on
  Linux the kernel sends it SIGKILL, ``prctl(PR_SET_PDEATHSIG)``; elsewhere a
  watcher thread notices the new parent), so a killed ``arl compare`` leaves
  no workers behind, and with them gone multiprocessing's resource tracker
  reads end-of-file and exits too. The killed jobs resume from their last
  checkpoint on the next ``arl compare``.
* ``ray``: one Ray task per job (``num_cpus=1``) on a local Ray instance of
  ``workers`` CPUs, or on the cluster at ``address``. The output directory must
  be on a file system every node sees (see docs/compare.md).

A job that raises ends the whole sweep with one :class:`ToolkitError` naming
the job; the other jobs are stopped and nothing is tabulated.
"""

from __future__ import annotations

import ctypes
import os
import queue as queue_module
import signal
import socket
import sys
import threading
import time
from concurrent.futures import (
    FIRST_COMPLETED,
    Executor,
    ProcessPoolExecutor,
    ThreadPoolExecutor,
    wait,
)
from dataclasses import dataclass
from typing import Any, Callable

from arl.shared.config import require
from arl.shared.errors import ToolkitError

BACKENDS = ("local", "ray")
#: the thread settings every job runs with, on every backend (identical inputs give identical numbers)
THREAD_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}


def check_job_settings(config) -> None:
    """The scheduling and interval settings every experiment config has (``workers``, ``backend``,
    ``address``, ``bootstrap_reps``, ``confidence``), each refused in one line naming its flag."""
    require(config.workers >= 1, "--workers", f"must be >= 1, got {config.workers}")
    require(config.backend in BACKENDS, "--backend", f"must be one of {', '.join(BACKENDS)}, got {config.backend!r}")
    require(config.address is None or config.backend == "ray", "--address", "needs --backend ray")
    require(config.bootstrap_reps >= 100, "bootstrap_reps", f"must be >= 100, got {config.bootstrap_reps}")
    require(0.0 < config.confidence < 1.0, "confidence", f"must be in (0, 1), got {config.confidence}")


@dataclass
class Job:
    """One unit of work: train-and-evaluate a learned method, or evaluate a baseline."""

    key: str
    """``<method>_s<seed>``: names the run directory and the cached evaluation."""
    method: str
    seed: int
    run: Callable[[Job], str]
    """Module-level function doing the work (``run(job)``); returns the key."""
    train_weight: float
    """Estimated seconds of training still to do (0 for baselines and finished runs)."""
    eval_weight: float
    """Estimated seconds of its evaluation on the suite."""
    payload: dict[str, Any]
    """Plain data the worker needs (paths, config dicts)."""

    @property
    def weight(self) -> float:
        return self.train_weight + self.eval_weight


# -- inside a worker ---------------------------------------------------------------------------
_EVENTS = None  # the worker's queue of progress events (local backend only)


def _init_worker(events, parent_pid: int | None = None) -> None:
    """Set up a worker: one thread, the progress queue, and (in a spawned process) death with its parent."""
    global _EVENTS
    if parent_pid is not None:
        die_with_parent(parent_pid)
    _single_thread()
    _EVENTS = events


#: prctl option: the signal this process gets when its parent dies (linux/prctl.h)
_PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int) -> None:
    """End this process when ``parent_pid`` (the process that spawned it) dies, however it dies.

    Linux: the kernel sends SIGKILL (``prctl(PR_SET_PDEATHSIG)``). Elsewhere: a
    daemon thread polls ``os.getppid()`` once a second (an orphan is adopted by
    another process). Either way, a parent that died before this call ends the process here.
    """
    armed = False
    if sys.platform.startswith("linux"):
        try:
            armed = ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0
        except (OSError, AttributeError):
            armed = False
    if os.getppid() != parent_pid:
        os._exit(1)
    if not armed:
        def watch() -> None:
            while os.getppid() == parent_pid:
                time.sleep(1.0)
            os._exit(1)

        threading.Thread(target=watch, name="die-with-parent", daemon=True).start()


def _single_thread() -> None:
    for name, value in THREAD_ENV.items():
        os.environ.setdefault(name, value)
    import torch

    torch.set_num_threads(1)  # small networks: one thread is faster, and the same on every backend


def emit(*event) -> None:
    """Report progress ``(key, kind, ...)`` to the parent's bar (a no-op where nobody listens)."""
    if _EVENTS is not None:
        _EVENTS.put(event)


def _run_in_ray(job: Job) -> str:
    _single_thread()
    return job.run(job)


# -- errors ------------------------------------------------------------------------------------
def _one_line(text: Any, last: bool = False) -> str:
    lines = [x.strip() for x in str(text).strip().splitlines() if x.strip()]
    return (lines[-1] if last else lines[0]) if lines else ""


def job_failed(job: Job, err: BaseException, traceback_text: bool = False) -> ToolkitError:
    """The one-line error of a job that raised ``err`` in a worker.

    ``traceback_text``: ``err``'s message is a formatted traceback (a Ray error
    without its cause), whose last line names the exception.
    """
    if isinstance(err, ToolkitError):
        what = _one_line(err)
    elif traceback_text:
        what = _one_line(err, last=True)
    else:
        what = f"{type(err).__name__}: {_one_line(err)}".rstrip(": ")
    return ToolkitError(f"compare job {job.key} ({job.method}, seed {job.seed}) failed: {what}; "
                        "nothing was tabulated, and finished jobs are reused when you run the same "
                        "`arl compare` again")


# -- the local process pool ----------------------------------------------------------------------
def run_local(jobs: list[Job], workers: int, on_event: Callable[[tuple], None],
              on_tick: Callable[[], None]) -> None:
    """Run ``jobs`` in ``workers`` spawned processes (1: a thread here); longest first as given."""
    if not jobs:
        return
    workers = min(workers, len(jobs))
    executor: Executor
    if workers == 1:
        events: Any = queue_module.Queue()
        executor = ThreadPoolExecutor(1, initializer=_init_worker, initargs=(events,))
    else:
        import multiprocessing

        ctx = multiprocessing.get_context("spawn")  # no forked torch/OpenMP state in the children
        events = ctx.Queue()
        for name, value in THREAD_ENV.items():
            os.environ.setdefault(name, value)  # inherited by the spawned workers
        executor = ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker,
                                       initargs=(events, os.getpid()))
    futures = {executor.submit(job.run, job): job for job in jobs}
    pending = set(futures)
    try:
        while pending:
            finished, pending = wait(pending, timeout=1.0, return_when=FIRST_COMPLETED)
            while True:
                try:
                    on_event(events.get_nowait())
                except queue_module.Empty:
                    break
            for future in finished:
                err = future.exception()
                if err is not None:
                    raise job_failed(futures[future], err) from None
                on_event((future.result(), "done"))
            on_tick()
    except BaseException:
        # stop the other workers too (an interrupted run resumes from its last checkpoint next time)
        processes = list((getattr(executor, "_processes", None) or {}).values())  # before shutdown drops them
        executor.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            process.terminate()
        for process in processes:
            process.join(timeout=10)
        raise
    executor.shutdown(wait=True)


# -- Ray ---------------------------------------------------------------------------------------------
def _probe(address: str, timeout: float = 5.0) -> None:
    """Fail fast, in one line, when ``host:port`` (or ``ray://host:port``) does not accept a connection."""
    if address == "auto" or address.startswith("local"):
        return
    hostport = address.split("://", 1)[-1].rstrip("/")
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        raise ToolkitError(f"--address {address!r}: expected HOST:PORT (the head node's GCS, e.g. 10.0.0.5:6379), "
                           "ray://HOST:PORT (Ray Client) or auto")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout):
            pass
    except OSError as err:
        raise ToolkitError(f"--address {address}: no Ray cluster answers there ({err.strerror or err}); "
                           "start one with `ray start --head` or check the address") from None


class RaySession:
    """A connection to Ray for one sweep: joins ``address`` (or the already-initialised Ray), else starts
    a local instance of ``workers`` CPUs; closes only what it started."""

    def __init__(self, address: str | None, workers: int):
        try:
            import ray
        except ImportError:
            raise ToolkitError("--backend ray needs Ray: pip install ray (or pip install -e '.[test]')") from None
        self.ray = ray
        self.started = False
        if ray.is_initialized():
            return
        if address:
            _probe(address)
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, "logging_level": "WARNING"}
        if not address:
            kwargs["num_cpus"] = workers
        try:
            ray.init(address=address, **kwargs)
        except Exception as err:  # Ray raises ConnectionError, RuntimeError, ValueError ... for a bad cluster
            raise ToolkitError(f"--backend ray: cannot connect to Ray"
                               f"{f' at {address}' if address else ''} ({type(err).__name__}: "
                               f"{_one_line(err)})") from None
        self.started = True

    def close(self) -> None:
        if self.started:
            self.ray.shutdown()
            self.started = False


def run_ray(jobs: list[Job], session: RaySession, on_event: Callable[[tuple], None],
            on_tick: Callable[[], None]) -> None:
    """Run ``jobs`` as Ray tasks of one CPU each, submitted longest first."""
    if not jobs:
        return
    ray = session.ray
    # the thread settings go with every task (not only with our ray.init), so a job computes the same
    # numbers on a Ray that somebody else started: BLAS libraries read them when the worker starts
    task = ray.remote(num_cpus=1, max_retries=0)(_run_in_ray).options(runtime_env={"env_vars": dict(THREAD_ENV)})
    refs = {task.remote(job): job for job in jobs}
    for job in jobs:
        on_event((job.key, "start"))  # queued or running: the bar reads its progress.csv either way
    pending = list(refs)
    try:
        while pending:
            finished, pending = ray.wait(pending, num_returns=1, timeout=1.0)
            for ref in finished:
                try:
                    on_event((ray.get(ref), "done"))
                except ray.exceptions.RayTaskError as err:
                    cause = getattr(err, "cause", None)
                    raise job_failed(refs[ref], cause or err, traceback_text=cause is None) from None
                except ray.exceptions.RayError as err:  # a worker or node died
                    raise job_failed(refs[ref], err, traceback_text=True) from None
            on_tick()
    except BaseException:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise


# -- the progress bar ----------------------------------------------------------------------------------
def _trained_steps(run_dir: str) -> int:
    """The last ``timesteps`` in a run's progress.csv (0 if none yet)."""
    try:
        with open(os.path.join(run_dir, "progress.csv"), "rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - 4096))
            last = f.read().decode(errors="ignore").strip().splitlines()[-1]
        return int(float(last.split(",")[0]))
    except (OSError, IndexError, ValueError):
        return 0


class Progress:
    """One tqdm bar over the whole sweep, weighted by each job's estimated seconds.

    A training job's share is read from its run's progress.csv
    (``payload["run_dir"]``, from ``payload["start_steps"]`` to
    ``payload["total_timesteps"]``); evaluation progress comes as events
    ``(key, "eval", done, total)`` where the backend delivers them (local).
    """

    def __init__(self, jobs: list[Job], skipped: int, enabled: bool):
        self.jobs = {j.key: j for j in jobs}
        self.total = sum(j.weight for j in jobs) or 1.0
        self.state: dict[str, dict[str, Any]] = {}
        self.finished: set[str] = set()
        self.bar = None
        if enabled:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=100.0, desc=f"compare: {len(jobs)} jobs ({skipped} reused)",
                            bar_format="{desc} {percentage:3.0f}%|{bar}| {elapsed}<{remaining} {postfix}",
                            dynamic_ncols=True, mininterval=1.0, disable=None)  # None: off without a terminal

    def event(self, event: tuple) -> None:
        key, kind = event[0], event[1]
        st = self.state.setdefault(key, {"eval": 0.0})
        if kind == "eval":
            st["eval"] = event[2] / event[3]
        elif kind == "done":
            self.finished.add(key)

    def _fraction_done(self, job: Job) -> tuple[float, str]:
        if job.key in self.finished:
            return job.weight, ""
        st = self.state.get(job.key)
        if st is None:
            return 0.0, ""
        done = st["eval"] * job.eval_weight
        p = job.payload
        if job.train_weight > 0 and "run_dir" in p:
            start = p.get("start_steps", 0)
            left = max(p["total_timesteps"] - start, 1)
            train_frac = 1.0 if st["eval"] > 0 else min(1.0, max(0, _trained_steps(p["run_dir"]) - start) / left)
            done += train_frac * job.train_weight
            what = f"eval {st['eval']:.0%}" if st["eval"] > 0 else f"train {train_frac:.0%}"
        else:
            what = f"eval {st['eval']:.0%}"
        return done, f"{job.key} {what}"

    def refresh(self) -> None:
        if self.bar is None:
            return
        done, running = 0.0, []
        for job in self.jobs.values():
            d, label = self._fraction_done(job)
            done += d
            if label:
                running.append(label)
        self.bar.n = round(100.0 * done / self.total, 1)
        self.bar.set_postfix_str(f"{len(self.finished)}/{len(self.jobs)} done; " + ", ".join(running[:4]),
                                 refresh=False)
        self.bar.refresh()

    def close(self, failed: bool = False) -> None:
        """Finish the bar; after a failure erase it, so the error is the one line left."""
        if self.bar is not None:
            if failed:
                self.bar.leave = False
            else:
                self.refresh()
            self.bar.close()


def run_jobs(jobs: list[Job], backend: str = "local", workers: int = 2, session: RaySession | None = None,
             skipped: int = 0, progress: bool = True) -> None:
    """Run every job on ``backend`` ("local", or "ray" through an open :class:`RaySession`)."""
    bar = Progress(jobs, skipped, progress)
    try:
        if backend == "local":
            run_local(jobs, workers, bar.event, bar.refresh)
        elif backend == "ray":
            if session is None:
                raise ToolkitError("the ray backend needs a RaySession (open it before writing anything)")
            run_ray(jobs, session, bar.event, bar.refresh)
        else:
            raise ToolkitError(f"unknown backend {backend!r}; known: {', '.join(BACKENDS)}")
    except BaseException:
        bar.close(failed=True)
        raise
    bar.close()
