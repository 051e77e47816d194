"""Episodes played by Ray workers, on this machine or on a Ray cluster (``--workers N``).

Why Ray core and not a pool of our own: Ray already schedules tasks over the CPUs of every
machine of a cluster, moves the weights once through its object store, notices a worker that
died, and cleans up the processes it started. What is ours is small and read top to bottom here:

- a :class:`Batch` is a group of episodes that share one ``setup`` (what builds the env and the
  policy: expensive, so a worker builds it once and keeps it) and one ``play`` (what plays one
  episode from its job, a scenario seed). The serial path and the Ray path call the same two
  functions, so ``--workers 2`` gives the serial results episode by episode and bit for bit;
- every episode is one Ray task; a task whose worker died (``kill -9``, a lost node) is sent
  again, and the number re-run is reported;
- the Ray this command starts (no ``--address``) ends with the command, also on Ctrl-C.

Ray is imported only here and only when ``--workers`` is above 1 or ``--address`` is given.
"""

from __future__ import annotations

import contextlib
import os
import socket
import sys
from collections import OrderedDict
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

RAY_INSTALL = "pip install 'egoseek[ray]'"
MIN_RAY = (2, 40)
"""The oldest Ray accepted (with everything of :data:`RAY_NEEDS`); the `ray` extra pins the one
the tests run with, 2.61.0."""
RAY_NEEDS = ("init", "shutdown", "remote", "put", "get", "wait", "kill", "cluster_resources",
             "exceptions.WorkerCrashedError", "exceptions.NodeDiedError",
             "exceptions.OutOfMemoryError", "exceptions.RayActorError")  # fmt: skip
"""What this module uses of Ray; a Ray without one of them is refused at start."""
THREAD_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
"""One thread per worker: Ray runs one episode per CPU, more threads would only compete."""
DEFAULT_MEMORY_GB = 16.0
"""``--memory-limit``'s default: what Ray may use on this machine in all (fits a 24 GB one)."""
OBJECT_STORE_SHARE = 0.125  # of the memory limit; the weights and results are a few MB
ADDRESS_TIMEOUT_S = 10.0
GRPC_TIMEOUT_S = 5.0
RETRIES = 3
"""How many times one episode is sent again after its worker died."""
CACHE = 2
"""Built setups a worker keeps (a Table 1 moves through its cells one after the other)."""


class WorkerError(Exception):
    """A user error about Ray or the cluster: one line on stderr."""


@dataclass(frozen=True)
class Batch:
    """Episodes that share a ``setup`` (picklable; builds what ``play`` needs) and a ``play``
    (a module-level function ``play(built, job) -> result``), one per job."""

    setup: Callable[[], Any]
    play: Callable[[Any, Any], Any]
    jobs: Sequence[Any]


@dataclass
class Outcome:
    """Each batch's results in job order, and how many episodes were played again."""

    results: list[list[Any]]
    rerun: int = 0


@dataclass
class Pool:
    """A connected Ray: ``workers`` episodes run at once; ``memory_per_task`` (bytes, or None on
    a cluster) is what each episode task reserves."""

    ray: Any
    workers: int
    memory_per_task: int | None = None
    remote: Any = field(default=None, repr=False)


# -- starting and connecting -----------------------------------------------------------------


def import_ray():
    """Ray, or a :class:`WorkerError` saying how to install it or which part is missing."""
    try:
        import ray
    except ImportError:
        raise WorkerError(
            f"--workers above 1 needs Ray, which is not installed: {RAY_INSTALL}"
        ) from None
    check_ray(ray)
    return ray


def check_ray(ray) -> None:
    """Refuse a Ray older than :data:`MIN_RAY` or without something of :data:`RAY_NEEDS`."""
    version = str(getattr(ray, "__version__", "0"))
    parts = tuple(int(p) for p in version.split(".")[:2] if p.isdigit())
    missing = [name for name in RAY_NEEDS if not _has(ray, name)]
    if parts < MIN_RAY or missing:
        lacks = f" (it lacks ray.{', ray.'.join(missing)})" if missing else ""
        need = ".".join(map(str, MIN_RAY))
        raise WorkerError(f"Ray {version} is too old for --workers{lacks}: egoseek needs Ray {need} "
                          f"or newer; {RAY_INSTALL} installs the tested one")  # fmt: skip


def _has(module, dotted: str) -> bool:
    obj = module
    for part in dotted.split("."):
        obj = getattr(obj, part, None)
        if obj is None:
            return False
    return True


@contextlib.contextmanager
def ray_pool(workers: int, address: str | None = None, memory_limit_gb: float | None = None,
             command: str = "egoseek") -> Iterator[Pool]:  # fmt: skip
    """Connect to the cluster at ``address`` (``auto``: the one ``ray start`` made here) or
    start a Ray of ``workers`` CPUs on this machine; disconnect (and stop what was started) at
    the end, also on Ctrl-C."""
    if workers < 1:
        raise WorkerError(f"--workers must be 1 or more, got {workers}")
    if address is not None:
        check_address(address)
    ray = import_ray()
    memory = int((memory_limit_gb or DEFAULT_MEMORY_GB) * 1024**3)
    # Ray prints what its raylets report (a worker that died, ...) on stdout; on stderr it
    # stays out of the command's --json
    with contextlib.redirect_stdout(sys.stderr), _connected(ray):
        if address is None:
            pool = _start_local(ray, workers, memory, command)
        else:
            pool = _connect(ray, workers, address, command)
        pool.remote = ray.remote(num_cpus=1, max_retries=0)(_play_in_worker)
        yield pool


@contextlib.contextmanager
def _connected(ray) -> Iterator[None]:
    """``ray.shutdown()`` at the end whatever happens: it stops the Ray this process started."""
    try:
        yield
    finally:
        ray.shutdown()


def _start_local(ray, workers: int, memory: int, command: str) -> Pool:
    cpus = os.cpu_count() or 1
    if workers > cpus:
        print(f"{command}: --workers {workers} is more than this machine's {cpus} CPUs: "
              f"{workers} workers will run, sharing them", file=sys.stderr)  # fmt: skip
    store = max(int(memory * OBJECT_STORE_SHARE), 100 * 1024**2)
    # Ray cannot bind loopback only: say so, and keep its token authentication on
    os.environ.setdefault("RAY_AUTH_MODE", "token")
    print(f"{command}: starting a local Ray of {workers} workers; its processes listen on every "
          "interface of this machine, guarded by Ray's token (docs/scale.md, What is exposed)",
          file=sys.stderr)  # fmt: skip
    # address="local": a Ray of our own even where `ray start` runs one (ray.init would join it)
    ray.init(address="local", num_cpus=workers, object_store_memory=store,
             _memory=memory - store, include_dashboard=False, log_to_driver=False,
             logging_level="ERROR", runtime_env={"env_vars": THREAD_ENV})  # fmt: skip
    return Pool(ray, workers, memory_per_task=(memory - store) // workers)


def _connect(ray, workers: int, address: str, command: str) -> Pool:
    try:
        ray.init(address=address, log_to_driver=False, logging_level="ERROR",
                 runtime_env={"env_vars": THREAD_ENV})  # fmt: skip
    except (ConnectionError, RuntimeError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise WorkerError(f"--address {address}: cannot join that Ray cluster ({first})") from None
    cpus = int(ray.cluster_resources().get("CPU", 0))
    if workers > cpus:
        print(f"{command}: --workers {workers} but the cluster has {cpus} CPUs: {cpus} workers "
              "will run", file=sys.stderr)  # fmt: skip
        workers = max(cpus, 1)
    return Pool(ray, workers)


def check_address(address: str) -> None:
    """A :class:`WorkerError` within seconds when nothing answers at ``address``: Ray itself
    keeps trying to reach a cluster for a minute or more before it gives up."""
    resolved = address
    if address == "auto":
        resolved = os.environ.get("RAY_ADDRESS") or _current_cluster()
        if not resolved:
            raise WorkerError("--address auto: no Ray cluster runs on this machine; start one with "
                              "`ray start --head --num-cpus N`, or leave out --address for a "
                              "Ray of this command's own")  # fmt: skip
    host, _, port = resolved.removeprefix("ray://").rpartition(":")
    if not host or not port.isdigit():
        raise WorkerError(f"--address {address}: expected HOST:PORT (the head's GCS address that "
                          "`ray start --head` prints) or auto")  # fmt: skip
    try:
        socket.create_connection((host, int(port)), timeout=ADDRESS_TIMEOUT_S).close()
    except OSError as exc:
        raise WorkerError(f"--address {address}: no Ray cluster answers at {host}:{port} "
                          f"({exc.strerror or exc}); is `ray start --head` running there?") from None  # fmt: skip
    if not _speaks_grpc(f"{host}:{port}"):
        raise WorkerError(f"--address {address}: {host}:{port} answers but is no Ray cluster (Ray's "
                          "GCS speaks gRPC); give the address `ray start --head` prints")  # fmt: skip


def _speaks_grpc(target: str) -> bool:
    """Whether a gRPC server answers at ``target`` (within :data:`GRPC_TIMEOUT_S`; a peer that
    drops the handshake fails at once): a port of something else would keep ``ray.init``
    retrying for minutes."""
    import threading

    import grpc  # with Ray's `ray` extra (and tensorboard)

    settled, states = threading.Event(), []
    final = (grpc.ChannelConnectivity.READY, grpc.ChannelConnectivity.TRANSIENT_FAILURE)

    def seen(state) -> None:
        if state in final:
            states.append(state)
            settled.set()

    with grpc.insecure_channel(target) as channel:
        channel.subscribe(seen, try_to_connect=True)
        settled.wait(GRPC_TIMEOUT_S)
        channel.unsubscribe(seen)
    return bool(states) and states[0] == grpc.ChannelConnectivity.READY


def _current_cluster() -> str | None:
    """The address ``ray start --head`` last wrote on this machine (what Ray's ``auto`` reads)."""
    import tempfile

    path = Path(tempfile.gettempdir()) / "ray" / "ray_current_cluster"
    try:
        return path.read_text().strip() or None
    except OSError:
        return None


# -- running episodes ------------------------------------------------------------------------


def run_batches(batches: Sequence[Batch], pool: Pool | None = None, progress: bool = True,
                desc: str = "episodes", bar=None) -> Outcome:  # fmt: skip
    """Every job of every batch, in this process (``pool`` None) or as Ray tasks; results in
    job order either way. A progress bar counts finished episodes: ``bar``, an open one that
    counts more than these (a training run's), or one of its own."""
    from tqdm import tqdm

    total = sum(len(b.jobs) for b in batches)
    with tqdm(total=total, desc=desc, disable=not progress, dynamic_ncols=True, leave=False,
              file=sys.stderr) if bar is None else contextlib.nullcontext(bar) as bar:  # fmt: skip
        if pool is None:
            return Outcome([_run_serial(b, bar) for b in batches])
        return _run_ray(batches, pool, bar)


def _run_serial(batch: Batch, bar) -> list[Any]:
    built = batch.setup()
    try:
        results = []
        for job in batch.jobs:
            results.append(batch.play(built, job))
            bar.update()
        return results
    finally:
        _close(built)


def _run_ray(batches: Sequence[Batch], pool: Pool, bar) -> Outcome:
    """At most ``pool.workers`` tasks in flight, submitted in batch order; a task whose worker
    died is submitted again (up to :data:`RETRIES` times)."""
    ray = pool.ray
    e = ray.exceptions  # a worker killed, its node gone, or killed by Ray's memory monitor
    died = (e.WorkerCrashedError, e.NodeDiedError, e.OutOfMemoryError)
    setups = [_shipped(ray, b.setup) for b in batches]
    todo = [(i, j) for i, b in enumerate(batches) for j in range(len(b.jobs))]
    todo.reverse()  # pop() from the end: the first job first
    results: list[list[Any]] = [[None] * len(b.jobs) for b in batches]
    tries: dict[tuple[int, int], int] = {}
    running: dict[Any, tuple[int, int]] = {}
    rerun = 0
    options = {"memory": pool.memory_per_task} if pool.memory_per_task else {}
    while todo or running:
        while todo and len(running) < pool.workers:
            i, j = todo.pop()
            ref = pool.remote.options(**options).remote(
                setups[i], batches[i].play, batches[i].jobs[j]
            )
            running[ref] = (i, j)
        [ref], _ = ray.wait(list(running), num_returns=1)
        i, j = running.pop(ref)
        try:
            results[i][j] = ray.get(ref)
        except died:
            tries[i, j] = tries.get((i, j), 0) + 1
            if tries[i, j] > RETRIES:
                raise
            rerun += 1
            todo.append((i, j))
            continue
        bar.update()
    return Outcome(results, rerun)


def _shipped(ray, setup: Callable[[], Any]) -> tuple[str, list]:
    """``setup`` in Ray's object store, with a key of its content: a worker that built the same
    setup before (an earlier call, a benchmark's warm-up) uses what it built. The reference sits
    in a list so that the task gets the reference, not the object: it fetches it only to build."""
    import hashlib

    from ray import cloudpickle  # the serialiser Ray ships the setup with

    key = hashlib.sha256(cloudpickle.dumps(setup)).hexdigest()
    return key, [ray.put(setup)]


_BUILT: OrderedDict[str, Any] = OrderedDict()
"""In a worker process: the setups it built, by content key, the most recent last."""


def _play_in_worker(setup: tuple[str, list], play: Callable[[Any, Any], Any], job: Any) -> Any:
    """One episode in a Ray worker, its setup built on first use and kept for the next."""
    key, (ref,) = setup
    if key not in _BUILT:
        import ray

        _BUILT[key] = ray.get(ref)()
        if "torch" in sys.modules:  # a policy with a network (OMP_NUM_THREADS=1 says it too)
            sys.modules["torch"].set_num_threads(1)
        while len(_BUILT) > CACHE:
            _close(_BUILT.popitem(last=False)[1])
    _BUILT.move_to_end(key)
    return play(_BUILT[key], job)


def _close(built: Any) -> None:
    close = getattr(built, "close", None)
    if callable(close):
        close()


# -- the command line's flags ----------------------------------------------------------------


def add_worker_arguments(parser) -> None:
    """``--workers``, ``--address`` and ``--memory-limit``, the same on every verb that plays
    episodes (``eval``, ``eval --table1``, ``eval-fullbody``, ``bench scale``)."""
    group = parser.add_argument_group("Ray workers (docs/scale.md)")
    group.add_argument("--workers", type=int, default=1,
                       help="episodes played at once by Ray workers (1: in this process, no Ray)")  # fmt: skip
    group.add_argument("--address", default=None,
                       help="join this Ray cluster (auto: the one `ray start --head` runs here)")  # fmt: skip
    group.add_argument("--memory-limit", type=float, default=None, metavar="GB",
                       help=f"memory a local Ray may use in all ({DEFAULT_MEMORY_GB:g})")  # fmt: skip


@contextlib.contextmanager
def pool_from_args(args, command: str = "egoseek") -> Iterator[Pool | None]:
    """The :class:`Pool` the flags ask for, or None (``--workers 1``, no ``--address``: this
    process plays every episode and Ray is never imported)."""
    if args.workers < 1:
        raise WorkerError(f"--workers must be 1 or more, got {args.workers} (1 plays every "
                          "episode in this process)")  # fmt: skip
    if args.memory_limit is not None and args.memory_limit <= 0:
        raise WorkerError(
            f"--memory-limit must be a positive number of GB, got {args.memory_limit:g}"
        )
    if args.workers == 1 and args.address is None:
        yield None
        return
    with ray_pool(args.workers, args.address, args.memory_limit, command) as pool:
        yield pool
