"""Worker processes that solve the targets of one design side by side (issue 18.3).

Given the materials, the K targets of a design are independent: each has its own pressures,
equilibrium, factorized Hessian and Jacobian block. Threads cannot run them at once (the
assembly and the Newton loop hold the GIL: no gain, measured in
``benchmarks/bench_targets_parallel.py``); processes with one BLAS thread each can: on two cores,
two targets of 20,701 tets get their equilibria 1.9× and the whole optimization 1.24× sooner
(``benchmarks/bench_target_workers.py``; one process's threaded BLAS already speeds its Jacobian
solves).

A worker keeps what cannot cross a process boundary: the CHOLMOD factors, which are not
picklable, and which the Jacobian and the next trial's warm start reuse. It sends back only
what the optimizer needs in the main process: each equilibrium (positions, volumes, energy),
and each target's :math:`J^TJ` and :math:`J^Tr` over its local columns.

Workers are fresh interpreters, not forked: a forked child of a process that runs BLAS or DDS
threads can hang (it did once in the benchmark). They start once per process and every objective shares
them (:func:`shared_workers`). Each objective loads its problem into them and names its states
by integer keys; when the main process drops an objective or a state, the worker drops its copy
with the next request (:meth:`PneumaticObjective.close` at once). A worker runs in its own
session and ignores SIGINT (Ctrl-C is the main process's to handle); it ends when its socket
closes or, on Linux, when the main process dies. Idle workers stay until the process exits.
"""

from __future__ import annotations

import atexit
import collections
import dataclasses
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Sequence
from multiprocessing.connection import Connection
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from ..fem.equilibrium import EquilibriumResult
    from ..fem.elastic import ElasticModel
    from .problem import Factorization, PneumaticObjective, RightHandSides

# BLAS and OpenMP thread counts of a worker, set in its environment before it imports numpy.
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def available_cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


class WorkerError(RuntimeError):
    """A target worker failed or died; the message carries its traceback."""


# --- the worker side ----------------------------------------------------------------------------

@dataclasses.dataclass
class _StateCopy:
    """A worker's part of one state: the equilibria of its targets and what they leave behind."""

    logits: NDArray[np.float64]
    scaled_pressures: NDArray[np.float64]
    model: ElasticModel
    equilibria: dict[int, EquilibriumResult] = dataclasses.field(default_factory=dict)
    factors: dict[int, Factorization | None] = dataclasses.field(default_factory=dict)
    # From a linearization at this state, per target: the factorization and the right-hand sides.
    linear: dict[int, tuple[Factorization, RightHandSides]] = dataclasses.field(default_factory=dict)


class _WorkerObjective:
    """One objective loaded into a worker: a serial :class:`PneumaticObjective` and its states."""

    def __init__(self, objective: PneumaticObjective) -> None:
        self.objective = objective
        self.states: dict[int, _StateCopy] = {}

    def _state(self, copy: _StateCopy, rotations: NDArray[np.float64], translations: NDArray[np.float64]) -> Any:
        """A :class:`State` holding this worker's targets (the others' slots are None)."""
        from .problem import State

        k = self.objective.n_targets
        return State(copy.logits, copy.scaled_pressures, rotations, translations,
                     [copy.equilibria.get(j) for j in range(k)],  # type: ignore[misc]
                     copy.model, [copy.factors.get(j) for j in range(k)])

    def solve(self, key: int, logits: NDArray[np.float64], scaled_pressures: NDArray[np.float64],
              jobs: Sequence[tuple[int, NDArray[np.float64] | None]], trial: bool
              ) -> list[tuple[int, EquilibriumResult | None]]:
        objective = self.objective
        model = objective.material_model(logits)
        copy = _StateCopy(logits, scaled_pressures, model)
        self.states[key] = copy
        fem_params = objective.trial_fem_params if trial else objective.fem_params
        out: list[tuple[int, EquilibriumResult | None]] = []
        for j, guess in jobs:
            result = objective._solve_one(model, scaled_pressures[j] * objective.pressure_scale, guess, fem_params)
            if result is not None:
                copy.equilibria[j] = result
                copy.factors[j] = objective._newton_factor(result)
            out.append((j, result))
        return out

    def retract(self, base_key: int, key: int, logits: NDArray[np.float64], scaled_pressures: NDArray[np.float64],
                dt: NDArray[np.float64], dq: NDArray[np.float64], jobs: Sequence[int]
                ) -> list[tuple[int, EquilibriumResult | None]]:
        base = self.states[base_key]
        guesses = []
        for j in jobs:
            factor, rhs = base.linear[j]
            guesses.append((j, self.objective.predicted_positions(base.equilibria[j].x, factor, rhs, dt, dq[j])))
        return self.solve(key, logits, scaled_pressures, guesses, trial=True)

    def linearize(self, key: int, rotations: NDArray[np.float64], translations: NDArray[np.float64],
                  jobs: Sequence[tuple[int, NDArray[np.float64]]]
                  ) -> list[tuple[int, NDArray[np.float64], NDArray[np.float64], bool]]:
        """Per job ``(j, target j's residual, computed by the main process)``: JᵀJ, Jᵀr and
        whether the Hessian needed the LU fallback."""
        objective = self.objective
        copy = self.states[key]
        state = self._state(copy, rotations, translations)
        out = []
        for j, residual in jobs:
            factor, indefinite = objective._factorize(j, state)
            rhs = objective._right_hand_sides(j, state)
            jacobian = objective.target_jacobian(j, state, factor, rhs)
            copy.linear[j] = (factor, rhs)
            out.append((j, jacobian.T @ jacobian, jacobian.T @ residual, indefinite))
        return out


def _die_with(parent: int) -> None:
    """Have the kernel kill this worker when ``parent`` dies (Linux): a parent killed without its
    exit handlers must not leave a worker busy with a long solve, holding its pipes open."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    pr_set_pdeathsig = 1
    ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGKILL)
    if os.getppid() != parent:  # the parent died before the request took effect
        os._exit(1)


def serve(descriptor: int, parent: int) -> None:
    """A worker's loop on the socket ``descriptor``: answer each request until it closes or
    ``stop`` comes. ``parent``: the main process's pid."""
    _die_with(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    connection = Connection(descriptor)
    from .problem import PneumaticObjective

    objectives: dict[int, _WorkerObjective] = {}
    while True:
        try:
            releases, command, arguments = connection.recv()
        except (EOFError, OSError):
            return
        for release in releases:
            if release[0] == "drop":
                objectives.pop(release[1], None)
            elif release[1] in objectives:
                objectives[release[1]].states.pop(release[2], None)
        if command == "stop":
            return
        try:
            if command == "load":
                uid, problem, params, fem_params, backend = arguments
                serial = dataclasses.replace(params, target_processes=1)
                objectives[uid] = _WorkerObjective(PneumaticObjective(problem, serial, fem_params, backend))
                reply: Any = None
            elif command == "cpu":
                reply = time.process_time()
            elif command == "count":
                reply = sum(len(o.states) for o in objectives.values()), len(objectives)
            else:
                uid, *rest = arguments
                reply = getattr(objectives[uid], command)(*rest)
            message: tuple[str, Any] = ("ok", reply)
        except Exception as error:  # sent to the main process, which raises it there
            message = ("error", (error, traceback.format_exc()))
        try:
            connection.send(message)
        except (BrokenPipeError, OSError):
            return
        except Exception as error:  # an unpicklable exception or reply
            connection.send(("error", (None, f"{type(error).__name__}: {error}\n{traceback.format_exc()}")))


# --- the main side ------------------------------------------------------------------------------

class TargetWorkers:
    """Worker processes, each with its own socket; one request batch at a time.

    ``broken``: the workers are stopped (closed, interrupted in a request, one died, or this is
    a forked copy of the process that started them); :func:`shared_workers` then starts new ones.
    """

    def __init__(self, n_workers: int, threads_per_worker: int = 1) -> None:
        self.n_workers = n_workers
        self.broken = False
        # Reentrant: close() takes it too, and is called while a request holds it.
        self._lock = threading.RLock()
        # Finalizers append here from any thread, also during a request of their own thread,
        # so it is a deque (atomic appends and pops), not something behind the lock.
        self._releases: collections.deque[tuple[Any, ...]] = collections.deque()
        self._connections: list[Connection] = []
        self._processes: list[subprocess.Popen[bytes]] = []
        # A fresh interpreter that imports this module only. (multiprocessing's spawn would run
        # the caller's main script again in the child, which fails in a script without an
        # ``if __name__ == "__main__"`` guard.) It inherits this process's import path, and its
        # BLAS starts with ``threads_per_worker`` threads. Its own session: a Ctrl-C at the
        # terminal is the main process's to handle, even while the worker is still importing.
        environment = dict(os.environ)
        environment.update({name: str(threads_per_worker) for name in THREAD_VARIABLES})
        environment["PYTHONPATH"] = os.pathsep.join(path for path in sys.path if path)
        for _ in range(n_workers):
            mine, theirs = socket.socketpair()
            code = f"from pneu_ros.optimize.target_workers import serve; serve({theirs.fileno()}, {os.getpid()})"
            process = subprocess.Popen([sys.executable, "-c", code], pass_fds=(theirs.fileno(),), env=environment,
                                       stdin=subprocess.DEVNULL, start_new_session=True)
            theirs.close()
            self._connections.append(Connection(mine.detach()))
            self._processes.append(process)

    def release(self, *release: Any) -> None:
        """Have every worker drop an objective (``"drop", uid``) or a state (``"forget", uid, key``)
        with its next request (called by finalizers: it only appends to a deque)."""
        self._releases.append(release)

    def run(self, requests: dict[int, tuple[str, tuple[Any, ...]]]) -> dict[int, Any]:
        """Send ``{worker: (command, arguments)}`` to the workers at once; return their replies.

        An exception a worker raised is raised here (the workers stay in service); a worker that
        died, or an interruption between a request and its reply, stops them all."""
        with self._lock:
            if self.broken:
                raise WorkerError("the target workers are stopped")
            releases = []
            while self._releases:  # each release goes to every worker, in this batch
                releases.append(self._releases.popleft())
            try:
                replies, failure = self._exchange(requests, releases)
            except BaseException:
                # Interrupted between a request and its reply (Ctrl-C), or a worker is gone: the
                # replies still to come would answer the next request. Stop these workers; new
                # ones start on next use.
                self.close(wait=0.0)
                raise
            if failure is not None:
                raise failure
            return replies

    def _exchange(self, requests: dict[int, tuple[str, tuple[Any, ...]]], releases: list[tuple[Any, ...]]
                  ) -> tuple[dict[int, Any], Exception | None]:
        """One request per worker and every reply; the first exception a worker reported."""
        for worker, (command, arguments) in requests.items():
            try:
                self._connections[worker].send((releases, command, arguments))
            except (BrokenPipeError, OSError) as error:
                raise WorkerError(f"target worker {worker} is gone ({error})") from None
        replies = {}
        failure: Exception | None = None
        dead = None
        for worker in requests:
            try:
                status, reply = self._connections[worker].recv()
            except (EOFError, OSError):
                dead = dead or WorkerError(f"target worker {worker} died (exit code {self._processes[worker].poll()})")
                continue
            if status == "error":
                raised, text = reply
                # The worker's own exception (an InputError reads as it would in this process);
                # a KeyError (a state it does not hold) would say nothing without its traceback.
                failure = failure or (raised if isinstance(raised, Exception) and not isinstance(raised, KeyError)
                                      else WorkerError(f"target worker {worker} failed:\n{text}"))
            replies[worker] = reply
        if dead is not None:
            raise dead
        return replies, failure

    def broadcast(self, command: str, *arguments: Any) -> list[Any]:
        """The same request to every worker; their replies in worker order."""
        replies = self.run({w: (command, arguments) for w in range(self.n_workers)})
        return [replies[w] for w in range(self.n_workers)]

    def close(self, wait: float = 5.0) -> None:
        """Stop the workers: each gets ``wait`` s to finish what it is doing, then is killed.

        Without the lock within a second (another thread is in a long request, as at exit with a
        daemon thread designing), the workers are killed at once."""
        locked = self._lock.acquire(timeout=1.0)
        try:
            self.broken = True
            for connection in self._connections if locked else ():
                try:
                    connection.send(([], "stop", ()))
                except (BrokenPipeError, OSError):
                    pass
            for process in self._processes:
                try:
                    process.wait(timeout=wait if locked else 0.0)
                except subprocess.TimeoutExpired:
                    process.kill()
                    process.wait(timeout=5)
            for connection in self._connections if locked else ():
                connection.close()
            self._connections, self._processes = [], []
        finally:
            if locked:
                self._lock.release()

    def forget_in_fork(self) -> None:
        """In a forked child: these workers belong to the parent; never talk to them from here."""
        self.broken = True
        self._connections, self._processes = [], []
        self._lock = threading.RLock()


_SHARED: dict[tuple[int, int], TargetWorkers] = {}
_SHARED_LOCK = threading.Lock()


def shared_workers(n_workers: int) -> TargetWorkers:
    """This process's workers for ``n_workers`` at once, started on first use and stopped at exit.

    The cores are split between them: each worker's BLAS gets ``cores // n_workers`` threads."""
    threads = max(1, available_cores() // n_workers)
    with _SHARED_LOCK:
        workers = _SHARED.get((n_workers, threads))
        if workers is None or workers.broken:
            workers = _SHARED[(n_workers, threads)] = TargetWorkers(n_workers, threads)
        return workers


def _after_fork_in_child() -> None:
    """A forked child (a multiprocessing pool, say) inherits the parent's sockets: it must start
    workers of its own rather than interleave its requests with the parent's."""
    global _SHARED_LOCK
    for workers in _SHARED.values():
        workers.forget_in_fork()
    _SHARED.clear()
    _SHARED_LOCK = threading.Lock()


os.register_at_fork(after_in_child=_after_fork_in_child)


@atexit.register
def _close_shared() -> None:
    with _SHARED_LOCK:
        for workers in _SHARED.values():
            workers.close()
        _SHARED.clear()
