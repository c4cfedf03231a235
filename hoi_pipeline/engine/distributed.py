"""Data-parallel training on torch.distributed: a training loop launched in N processes, and the
few calls the loop makes to take part in it.

Launch. :func:`launch` runs ``fn(*args, device=..., **kwargs)`` in ``nproc`` processes on this
machine through torch's elastic launcher (``torch.distributed.launcher.api.elastic_launch``, what
``torchrun`` runs): one machine by torch's standalone rendezvous (c10d on a free local port),
several by its static rendezvous at node 0's ``HOST:PORT`` with this machine's node rank, as
``torchrun --nnodes M --node-rank R --master-addr HOST --master-port PORT`` does. Each process
joins the process group with gloo on the CPU, nccl on a GPU (``cuda`` becomes ``cuda:<local
rank>``), takes the launching process's torch threads divided among this machine's processes and
its deterministic-algorithms setting, ignores SIGINT (Ctrl-C stops the launching process, which
stops them) and dies with the launching process. Only global rank 0's return value comes back;
rank 0's log lines go to the launching process's ``log``.

Taking part. A loop seeded the same way in every process draws the *global* batch (its indices,
points, orders, noise) from the same generator in every process and keeps its own rows
(:func:`shard`), so the draws do not depend on the number of processes; after ``backward`` it
averages the gradients (:func:`average_gradients`: an explicit all-reduce, so loops that call
their model's parts rather than its ``forward`` need no DDP wrapper). With equal shards and
losses that are means over the batch, the mean of the shards' gradients is the global batch's,
so N processes at global batch B follow the one-process run at batch B to float rounding. Only
rank 0 validates, logs and writes (:func:`is_main`); state it read (a resume file) reaches the
others by :func:`broadcast_object`.

In one process (no process group) every function here is the identity or does nothing, so a loop
with these calls runs as it does without them.

torch is imported inside the functions: importing this module stays cheap (``hoi --help``).
"""

from __future__ import annotations

import contextlib
import datetime
import os
import signal
import threading
import uuid
from dataclasses import dataclass
from typing import Any, Callable, NamedTuple

COLLECTIVE_TIMEOUT = datetime.timedelta(hours=2)  # the others wait this long while rank 0 validates
_DONE = None  # the log queue's end marker


# ------------------------------------------------------------------------------ the launch


@dataclass(frozen=True)
class Launch:
    """Where a data-parallel stage trains.

    nproc: processes on this machine (1: in the calling process, no process group).
    nnodes: machines; each runs ``hoi run`` with the same stage and ``nproc``.
    node_rank: this machine's rank in [0, nnodes); node 0 holds global rank 0, which writes.
    rdzv_endpoint: HOST:PORT of node 0 where the machines meet (nnodes > 1).
    """

    nproc: int = 1
    nnodes: int = 1
    node_rank: int = 0
    rdzv_endpoint: str = ""

    @property
    def world_size(self) -> int:
        return self.nproc * self.nnodes

    def check(self) -> "Launch":
        """This launch, or a ValueError saying which option is wrong."""
        if self.nproc < 1 or self.nnodes < 1:
            raise ValueError(f"--nproc {self.nproc} --nnodes {self.nnodes}: both must be at least 1")
        if not 0 <= self.node_rank < self.nnodes:
            raise ValueError(f"--node-rank {self.node_rank}: must be in [0, {self.nnodes}) for --nnodes {self.nnodes}")
        if self.nnodes > 1:
            host, _, port = self.rdzv_endpoint.rpartition(":")
            if not host or not port.isdigit():
                raise ValueError(f"--rdzv-endpoint '{self.rdzv_endpoint}': --nnodes {self.nnodes} needs node 0's "
                                 "HOST:PORT, where the machines meet")
        return self


class NotMainNode(Exception):
    """This machine trained without global rank 0: node 0 has the result and writes it."""


def launch(spec: Launch, fn: Callable, args: tuple = (), kwargs: dict | None = None, *, device: str,
           log: Callable[[str], None] | None = None) -> Any:
    """``fn(*args, device=device, log=..., **kwargs)`` in ``spec.nproc`` processes of a world of
    ``spec.world_size``; global rank 0's return value.

    ``fn`` and the arguments must pickle (a module-level function; functools.partial for a
    callback). ``log`` receives rank 0's ``log`` calls in this process; the other ranks' go
    nowhere. With ``spec.world_size == 1`` ``fn`` simply runs here.

    Raises:
        NotMainNode: this machine's processes finished, global rank 0 ran on another.
        KeyboardInterrupt: Ctrl-C (SIGINT) stopped the launch; its processes were stopped.
        RuntimeError: a process failed; the message is its exception's.
    """
    kwargs = dict(kwargs or {})
    if spec.world_size == 1:
        return fn(*args, device=device, log=log or _no_log, **kwargs)
    import multiprocessing

    import torch
    from torch.distributed.elastic.multiprocessing.api import SignalException
    from torch.distributed.elastic.multiprocessing.errors import ChildFailedError
    from torch.distributed.launcher.api import LaunchConfig, elastic_launch

    spec.check()
    if spec.nnodes == 1:  # torchrun --standalone
        rdzv = dict(rdzv_backend="c10d", rdzv_endpoint="localhost:0", rdzv_configs={})
    else:  # torchrun --nnodes M --node-rank R --master-addr HOST --master-port PORT
        rdzv = dict(rdzv_backend="static", rdzv_endpoint=spec.rdzv_endpoint, rdzv_configs={"rank": spec.node_rank})
    config = LaunchConfig(min_nodes=spec.nnodes, max_nodes=spec.nnodes, nproc_per_node=spec.nproc,
                          run_id=f"hoi-{uuid.uuid4().hex[:12]}" if spec.nnodes == 1 else "hoi",
                          max_restarts=0, start_method="spawn", monitor_interval=0.2, **rdzv)
    queue = multiprocessing.get_context("spawn").Queue()
    threads = max(1, torch.get_num_threads() // spec.nproc)
    setup = {"device": device, "threads": threads, "deterministic": torch.are_deterministic_algorithms_enabled(),
             "parent": os.getpid()}
    failures: list[_Failure] = []
    relay = threading.Thread(target=_relay, args=(queue, log or _no_log, failures), daemon=True)
    relay.start()
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT)}
    try:
        with _quiet_elastic():
            results = elastic_launch(config, _worker)(fn, args, kwargs, setup, queue)
    except SignalException as e:
        if e.sigval == signal.SIGINT:
            raise KeyboardInterrupt from None
        raise
    except ChildFailedError as e:
        queue.put(_DONE)
        relay.join(timeout=5)
        if failures:  # the first process that failed said why before its peers lost it
            raise RuntimeError(f"rank {failures[0].rank} of the data-parallel training failed: "
                               f"{failures[0].message}") from None
        raise RuntimeError(_failure_message(e)) from None
    finally:
        for s, handler in saved.items():  # the launcher installs its own and leaves them
            signal.signal(s, handler)
        queue.put(_DONE)
        relay.join(timeout=5)
    if 0 not in results:
        raise NotMainNode(f"node {spec.node_rank} of {spec.nnodes} trained its {spec.nproc} process(es); node 0 "
                          "holds rank 0 and writes the result")
    return results[0]


def _no_log(message: str) -> None:
    pass


class _Failure(NamedTuple):
    """What a process that raised sends before it exits: its rank and its exception in one line.
    Its peers then fail too, in their collectives (a lost connection), and the launcher may see
    one of them exit first; the first _Failure is the cause."""

    rank: int
    message: str


def _relay(queue, log: Callable[[str], None], failures: list) -> None:
    while True:
        message = queue.get()
        if message is _DONE:
            return
        if isinstance(message, _Failure):
            failures.append(message)
        else:
            log(message)


class _QueueLog:
    """A ``log`` for rank 0 that hands its lines to the launching process."""

    def __init__(self, queue):
        self.queue = queue

    def __call__(self, message: str) -> None:
        self.queue.put(str(message))


@contextlib.contextmanager
def _quiet_elastic():
    """torch's launcher logs its set-up as warnings and a failed process's traceback as errors;
    the stage reports the failure in one line (:func:`_failure_message`), so they are left out
    while it runs."""
    import logging

    loggers = [logging.getLogger(n) for n in ("torch.distributed.elastic", "torch.distributed.launcher")]
    before = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        for lg, level in zip(loggers, before):
            lg.setLevel(level)


def _failure_message(e) -> str:
    """The failed process's exception, from the error file the launcher records: the first rank
    that failed of its own, not one that only lost a peer in a collective (its traceback ends in
    torch.distributed, ``Connection reset by peer``)."""
    found = []
    for rank, failure in sorted(e.failures.items()):
        message = failure.message
        stack = ""
        if isinstance(message, dict):
            inner = message.get("message", message)
            if isinstance(inner, dict):
                stack = str(inner.get("extraInfo", {}).get("py_callstack", ""))
                inner = inner.get("message", str(inner))
            message = inner
        text = str(message).strip()
        last = text.splitlines()[-1] if text else f"exit code {failure.exitcode}"
        found.append((rank, last, "distributed_c10d.py" in stack.strip().splitlines()[-3] if stack.strip() else False))
    if not found:
        return f"the data-parallel training failed: {e}"
    rank, last, _ = next((f for f in found if not f[2]), found[0])
    return f"rank {rank} of the data-parallel training failed: {last}"


def _die_with_parent(parent: int) -> None:
    """Ask Linux to kill this process when the launching process dies (even by SIGKILL), so that
    no orphan trains on and writes a resume state beside the rerun that resumes from it."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:  # the launching process died before the request: stop now
        os._exit(1)


def _worker(fn: Callable, args: tuple, kwargs: dict, setup: dict, queue) -> Any:
    """One process of the launch: join the group, run ``fn``, leave the group (the launcher
    records an exception in its error file, which :func:`_failure_message` reads)."""
    import torch
    import torch.distributed as td

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # the launcher's own parent is the agent in the launching process: its pid is setup["parent"]
    _die_with_parent(setup["parent"])
    device = setup["device"]
    local = int(os.environ.get("LOCAL_RANK", "0"))
    if str(device).startswith("cuda"):
        device = f"cuda:{local}"
        torch.cuda.set_device(device)
        backend = "nccl"
    else:
        backend = "gloo"
    torch.set_num_threads(setup["threads"])
    torch.use_deterministic_algorithms(setup["deterministic"], warn_only=True)
    td.init_process_group(backend, timeout=COLLECTIVE_TIMEOUT)
    rank = td.get_rank()
    try:
        out = fn(*args, device=device, log=_QueueLog(queue) if rank == 0 else _no_log, **kwargs)
    except Exception as e:
        queue.put(_Failure(rank, f"{type(e).__name__}: {e}"))
        raise
    finally:
        td.destroy_process_group()
    return out if rank == 0 else None


# ------------------------------------------------------------------------------ inside the loop


def _group() -> bool:
    import torch.distributed as td

    return td.is_available() and td.is_initialized()


def rank() -> int:
    """This process's global rank (0 without a process group)."""
    import torch.distributed as td

    return td.get_rank() if _group() else 0


def world_size() -> int:
    """Processes training together (1 without a process group)."""
    import torch.distributed as td

    return td.get_world_size() if _group() else 1


def is_main() -> bool:
    """Whether this process validates, logs and writes (global rank 0)."""
    return rank() == 0


def shard(n: int) -> slice:
    """This process's rows of a global batch of ``n`` rows: the ``rank``-th of ``world_size``
    equal, contiguous blocks (all of them in one process).

    Raises:
        ValueError: ``n`` is not a multiple of the world size.
    """
    w = world_size()
    if n % w:
        raise ValueError(f"a batch of {n} does not split into {w} equal shards (one per process)")
    b = n // w
    r = rank()
    return slice(r * b, (r + 1) * b)


def average_gradients(parameters) -> None:
    """Replace each parameter's gradient by its mean over the processes (one all-reduce of all
    gradients in a flat buffer). A parameter without a gradient in every process keeps none, as
    an optimiser step then skips it in one process too; one with a gradient in some processes
    only counts zeros for the others."""
    if world_size() == 1:
        return
    import torch
    import torch.distributed as td

    params = [p for p in parameters if p.requires_grad]
    if not params:
        return
    device = params[0].device
    has = torch.tensor([p.grad is not None for p in params], dtype=torch.float32, device=device)
    td.all_reduce(has)
    live = [p for p, h in zip(params, has.tolist()) if h > 0]
    for p in live:
        if p.grad is None:
            p.grad = torch.zeros_like(p)
    if not live:
        return
    flat = torch.cat([p.grad.reshape(-1) for p in live])
    td.all_reduce(flat)
    flat /= world_size()
    offset = 0
    for p in live:
        n = p.grad.numel()
        p.grad.copy_(flat[offset:offset + n].view_as(p.grad))
        offset += n


def mean(value: float) -> float:
    """A number (a shard's loss) averaged over the processes: the global batch's mean when the
    shards are equal."""
    if world_size() == 1:
        return float(value)
    import torch
    import torch.distributed as td

    t = torch.tensor([float(value)], dtype=torch.float64, device=_collective_device())
    td.all_reduce(t)
    return float(t.item()) / world_size()


def total(tensor):
    """``tensor`` summed over the processes, in place (counts each process made of its shard);
    returns it."""
    if world_size() > 1:
        import torch.distributed as td

        td.all_reduce(tensor)
    return tensor


def gather_rows(tensor):
    """The processes' ``tensor`` (each a shard's rows, the same shape) concatenated along dim 0
    in rank order: the global batch's rows, as :func:`shard` split them."""
    if world_size() == 1:
        return tensor
    import torch
    import torch.distributed as td

    tensor = tensor.contiguous()
    parts = [torch.empty_like(tensor) for _ in range(world_size())]
    td.all_gather(parts, tensor)
    return torch.cat(parts, 0)


def broadcast_module(module) -> None:
    """Rank 0's parameters and buffers copied into every process's ``module`` (the same start)."""
    if world_size() == 1:
        return
    import torch.distributed as td

    for t in list(module.parameters()) + list(module.buffers()):
        td.broadcast(t.data, src=0)


def broadcast_object(obj: Any) -> Any:
    """Rank 0's ``obj`` (any picklable value: a resume state) in every process."""
    if world_size() == 1:
        return obj
    import torch.distributed as td

    box = [obj if is_main() else None]
    td.broadcast_object_list(box, src=0, device=_collective_device())
    return box[0]


def _collective_device():
    """Where small collective tensors live: the current GPU under nccl, else the CPU."""
    import torch
    import torch.distributed as td

    if td.get_backend() == "nccl":
        return torch.device("cuda", torch.cuda.current_device())
    return torch.device("cpu")
