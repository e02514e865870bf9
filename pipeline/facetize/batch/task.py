"""The function each Dask task runs: one part, in a child process the worker can kill.

`run_part` is what the driver submits, once per part. It hands the part to a child
process (`facetize.batch.child`, started once per worker thread and then reused) and
waits for its answer while watching the clock (``timeout``) and the child's resident
memory (the worker's memory limit). A part that runs too long or grows too big is
stopped by killing the child, which is the only way to stop work inside the Rust core or
OpenCascade; the next part starts a fresh child. The child writes the output atomically
(a temporary name beside the target, then ``os.replace``), so an output is either
complete or absent.
"""

from __future__ import annotations

import atexit
import json
import os
import selectors
import socket
import subprocess
import sys
import threading
import time
from typing import Any

from .inputs import applicable_options

#: A file larger than the worker's memory over this factor is refused before loading.
FILE_SIZE_FACTOR = 4

#: Seconds between two looks at a running child.
_POLL = 0.1

#: Seconds a child may take to start (import facetize and the CAD kernel).
_START_TIMEOUT = 120.0


class ChildDiedError(Exception):
    """The child process ended without answering."""


class _Child:
    """A `facetize.batch.child` process and the pipes to it."""

    def __init__(self, threads: int | None) -> None:
        env = dict(os.environ)
        if threads:
            env["RAYON_NUM_THREADS"] = str(threads)
            env["OMP_NUM_THREADS"] = str(threads)
        self.process = subprocess.Popen(
            [sys.executable, "-m", "facetize.batch.child"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=None,
            env=env,
            bufsize=0,
        )
        self.threads = threads
        self._buffer = b""
        self.peak_seen = 0
        try:
            answer = self.receive(time.monotonic() + _START_TIMEOUT, None)
        except TimeoutError:
            raise ChildDiedError(
                f"the part process did not start within {_START_TIMEOUT:g} s"
            ) from None
        if "ready" not in answer:
            self.kill()
            raise ChildDiedError(f"the part process did not start: {answer}")

    def alive(self) -> bool:
        return self.process.poll() is None

    def kill(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
        self.process.wait()
        for stream in (self.process.stdin, self.process.stdout):
            if stream is not None:
                stream.close()

    def send(self, job: dict[str, Any]) -> None:
        assert self.process.stdin is not None
        try:
            self.process.stdin.write((json.dumps(job) + "\n").encode())
            self.process.stdin.flush()
        except OSError as err:
            raise ChildDiedError(f"the part process is gone ({err})") from None

    def rss(self) -> int:
        try:
            import psutil

            return int(psutil.Process(self.process.pid).memory_info().rss)
        except Exception:  # noqa: BLE001 - the child may just have ended
            return 0

    def receive(self, deadline: float | None, memory_limit: int | None) -> dict[str, Any]:
        """Return the child's next answer.

        Raises
        ------
        TimeoutError
            At `deadline` (the child is killed).
        MemoryError
            When the child's resident memory passes `memory_limit` (it is killed).
        ChildDiedError
            When the child ends without answering.
        """
        assert self.process.stdout is not None
        fd = self.process.stdout.fileno()
        with selectors.DefaultSelector() as selector:
            selector.register(fd, selectors.EVENT_READ)
            while b"\n" not in self._buffer:
                if deadline is not None and time.monotonic() > deadline:
                    self.kill()
                    raise TimeoutError
                rss = self.rss()
                self.peak_seen = max(self.peak_seen, rss)
                if memory_limit and rss > memory_limit:
                    self.kill()
                    raise MemoryError(rss)
                if selector.select(_POLL):
                    block = os.read(fd, 1 << 20)
                    if not block:
                        code = self.process.wait()
                        self.kill()
                        how = f"signal {-code}" if code < 0 else f"status {code}"
                        raise ChildDiedError(f"the part process died ({how})")
                    self._buffer += block
        line, self._buffer = self._buffer.split(b"\n", 1)
        return json.loads(line)


_IDLE: list[_Child] = []
_LOCK = threading.Lock()


def _take_child(threads: int | None) -> _Child:
    with _LOCK:
        while _IDLE:
            child = _IDLE.pop()
            if child.alive() and child.threads == threads:
                return child
            child.kill()
    return _Child(threads)


def _give_back(child: _Child) -> None:
    with _LOCK:
        _IDLE.append(child)


@atexit.register
def close_idle_children() -> None:
    """Stop the idle part processes (at exit: a worker leaves none running behind it)."""
    with _LOCK:
        while _IDLE:
            _IDLE.pop().kill()


def _worker_info() -> tuple[str, int | None]:
    """Return the worker's address (or host name and pid) and its memory limit."""
    try:
        from distributed import get_worker

        worker = get_worker()
    except (ImportError, ValueError):
        return f"{socket.gethostname()}:{os.getpid()}", None
    limit = getattr(getattr(worker, "memory_manager", None), "memory_limit", None)
    return str(worker.address), int(limit) if limit else None


def _size(nbytes: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if nbytes < 1024 or unit == "TiB":
            return f"{nbytes:.0f} {unit}" if unit == "B" else f"{nbytes:.1f} {unit}"
        nbytes /= 1024
    return f"{nbytes:.1f} TiB"  # pragma: no cover


def run_part(job: dict[str, Any]) -> dict[str, Any]:
    """Run one part on this worker and return its report row.

    Parameters
    ----------
    job : dict
        ``input``, ``output`` (absolute paths), ``options`` (canonical `simplify`
        options), ``timeout`` (seconds or None), ``memory_limit`` (bytes or None: the
        worker's own), ``threads`` (threads of the core per part, or None), ``attempt``.

    Returns
    -------
    dict
        ``status`` (``ok``, ``failed`` or ``refused``), ``error``, ``error_type``,
        ``retryable`` (a timeout or a crash, worth another attempt), ``input_sha256``,
        ``report`` (the `simplify` report, or None), ``seconds``, ``peak_memory``
        (bytes), ``worker``. Never raises for a bad part.
    """
    start = time.perf_counter()
    worker, worker_limit = _worker_info()
    limit = job.get("memory_limit") or worker_limit
    row: dict[str, Any] = {
        "status": "failed",
        "error": None,
        "error_type": None,
        "retryable": False,
        "input_sha256": None,
        "report": None,
        "peak_memory": None,
        "worker": worker,
    }
    path = job["input"]
    try:
        nbytes = os.path.getsize(path)
    except OSError as err:
        row.update(error=f"{path}: cannot read: {err.strerror}", error_type="InputError")
        return _finish(row, start)
    if limit and nbytes * FILE_SIZE_FACTOR > limit:
        row.update(
            status="refused",
            error=f"{path}: the file ({_size(nbytes)}) is larger than a worker can hold "
            f"(memory limit {_size(limit)}, about {FILE_SIZE_FACTOR}x the file needed); "
            "give the workers more memory (--max-memory) or split the part",
            error_type="ResourceError",
        )
        return _finish(row, start)
    grid_budget = job["options"].get("max_memory")
    if limit and grid_budget:
        grid_budget = min(int(grid_budget), limit // 2)
    child_job = {
        "input": path,
        "output": job["output"],
        "options": applicable_options(path, job["options"]),
        "max_memory": grid_budget,
    }
    timeout = job.get("timeout")
    child: _Child | None = None
    try:
        child = _take_child(job.get("threads"))
        started = time.monotonic()
        child.peak_seen = 0
        child.send(child_job)
        answer = child.receive(None if timeout is None else started + timeout, limit)
    except TimeoutError:
        row.update(
            error=f"{path}: timed out after {timeout:g} s (--timeout)",
            error_type="Timeout",
            retryable=True,
            peak_memory=(child.peak_seen or None) if child is not None else None,
        )
        return _finish(row, start)
    except MemoryError as err:
        row.update(
            status="refused",
            error=f"{path}: needs more memory than a worker holds (it reached "
            f"{_size(err.args[0])}, the limit is {_size(limit or 0)}); give the workers "
            "more memory (--max-memory) or use a coarser --pitch/--resolution",
            error_type="ResourceError",
            peak_memory=err.args[0],
        )
        return _finish(row, start)
    except ChildDiedError as err:
        row.update(error=f"{path}: {err}", error_type="ChildDied", retryable=True)
        return _finish(row, start)
    assert child is not None
    _give_back(child)
    row.update({k: answer.get(k) for k in ("status", "error", "error_type", "report")})
    row["input_sha256"] = answer.get("input_sha256")
    row["peak_memory"] = answer.get("peak_memory") or child.peak_seen or None
    return _finish(row, start)


def _finish(row: dict[str, Any], start: float) -> dict[str, Any]:
    row["seconds"] = round(time.perf_counter() - start, 4)
    return row
