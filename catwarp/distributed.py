"""Data-parallel training with torch.distributed: one process per GPU (NCCL) or CPU process (gloo).

Every rank steps its own worlds (environment seed offset by rank) and keeps a full copy of the
policy. What the ranks share, so that they stay identical and learn from the global batch:
  - initial parameters and normaliser state: broadcast from rank 0;
  - gradients: one all-reduce (mean) of a flat buffer per minibatch step;
  - advantages: normalised with the global mean and standard deviation;
  - the observation normaliser: each step's batch moments are reduced, so every rank merges the
    global batch (world_size x nworld observations);
  - CaT's c_max: max-reduced after every env step, which makes it the moving average of the global
    batch maximum (the EMA of a max over ranks equals the max of the ranks' EMAs from a common value);
  - the KL of the adaptive learning rate (mean), the loss statistics, the NaN/overflow counts and
    rank 0's clock, so that every rank takes the same decisions at the same iteration.
Only rank 0 writes logs and checkpoints. Collectives never run inside a captured CUDA graph: with
several ranks the PPO update runs eagerly and the rollout's normaliser update leaves its graph.

Launch with `catwarp train --gpus N` (spawns N processes) or `torchrun --nproc-per-node N -m
catwarp.cli train ...` (reads RANK, WORLD_SIZE, LOCAL_RANK).
"""

from __future__ import annotations

import dataclasses
import os
import socket
import sys
from collections.abc import Callable

import torch
import torch.distributed as tdist

from catwarp.leave import leave


@dataclasses.dataclass(frozen=True)
class Dist:
  """This process's place in the group; world_size 1 makes every collective a no-op."""

  rank: int = 0
  world_size: int = 1
  local_rank: int = 0

  @property
  def enabled(self) -> bool:
    return self.world_size > 1

  @property
  def is_main(self) -> bool:
    return self.rank == 0

  def all_reduce_(self, t: torch.Tensor, op: str = "sum") -> torch.Tensor:
    """In place over ranks: op in sum, mean, max. Returns t."""
    if self.enabled:
      if op == "mean":
        tdist.all_reduce(t, tdist.ReduceOp.SUM)
        t.div_(self.world_size)
      else:
        tdist.all_reduce(t, {"sum": tdist.ReduceOp.SUM, "max": tdist.ReduceOp.MAX}[op])
    return t

  def broadcast_(self, t: torch.Tensor, src: int = 0) -> torch.Tensor:
    if self.enabled:
      tdist.broadcast(t, src)
    return t

  def broadcast_module_(self, module: torch.nn.Module) -> None:
    """Rank 0's parameters and buffers everywhere."""
    if self.enabled:
      for t in [*module.parameters(), *module.buffers()]:
        tdist.broadcast(t.data, 0)

  def all_reduce_grads_(self, params: list[torch.nn.Parameter]) -> None:
    """Mean gradient over ranks, through one flat buffer (one collective per step)."""
    if not self.enabled:
      return
    grads = [p.grad for p in params]
    flat = torch.cat([g.reshape(-1) for g in grads])
    tdist.all_reduce(flat, tdist.ReduceOp.SUM)
    flat.div_(self.world_size)
    offset = 0
    for g in grads:
      g.copy_(flat[offset : offset + g.numel()].view_as(g))
      offset += g.numel()

  def barrier(self) -> None:
    if self.enabled:
      tdist.barrier()


SINGLE = Dist()


def on_cuda(device: str | None) -> bool:
  """Whether a run asked for `device` (None: CUDA when present) runs on CUDA."""
  return torch.cuda.is_available() if device is None else device.startswith("cuda")


def device_for(dist: Dist, device: str | None) -> str | None:
  """Each rank's device: cuda:<local_rank> when the run is on CUDA, else what was asked for."""
  if not dist.enabled:
    return device
  if on_cuda(device):
    if not torch.cuda.is_available():
      raise ValueError(f"device {device!r} asked for, but torch finds no CUDA device")
    return f"cuda:{dist.local_rank}"
  return device


def init(rank: int, world_size: int, local_rank: int, device: str | None) -> Dist:
  """Join the process group (NCCL on CUDA, gloo on the CPU) through MASTER_ADDR/MASTER_PORT."""
  d = Dist(rank, world_size, local_rank)
  if world_size > 1 and not tdist.is_initialized():
    cuda = on_cuda(device)
    if cuda:
      torch.cuda.set_device(local_rank)
    tdist.init_process_group("nccl" if cuda else "gloo", rank=rank, world_size=world_size)
  return d


def from_env(device: str | None) -> Dist | None:
  """The group torchrun describes in the environment, or None when not launched by torchrun."""
  if "WORLD_SIZE" not in os.environ or int(os.environ["WORLD_SIZE"]) <= 1:
    return None
  return init(int(os.environ["RANK"]), int(os.environ["WORLD_SIZE"]), int(os.environ.get("LOCAL_RANK", 0)), device)


def _free_port() -> int:
  with socket.socket() as s:
    s.bind(("127.0.0.1", 0))
    return s.getsockname()[1]


def _entry(rank: int, world_size: int, port: int, device: str | None, fn: Callable, args: tuple) -> None:
  os.setpgid(0, 0)  # signals come from the spawning process only (spawn's forward), once each
  os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
  d = init(rank, world_size, rank, device)
  code = 0
  try:
    fn(d, *args)
    d.barrier()  # no rank tears its process group down while another still talks to it
  except SystemExit as e:  # a rank that stops with its exit code (a signal, a one-line error)
    code = e.code if isinstance(e.code, int) else 1
  finally:  # an exception other than SystemExit passes on to torch's wrapper, which reports it
    if tdist.is_initialized():
      tdist.destroy_process_group()
  if os.environ.get("CATWARP_CLEAN_EXIT", "0") == "1":
    sys.exit(code)
  # Leave without the interpreter's teardown, on a clean finish too: with the process group's
  # threads just stopped, the teardown of C++ statics aborted a rank now and then (catwarp/leave.py).
  # Everything the rank writes (checkpoint, log lines, a scaling figure) is done.
  leave(code)


def spawn(fn: Callable, world_size: int, device: str | None, *args) -> None:
  """Run fn(dist, *args) in world_size new processes (one per GPU on CUDA); raises if any fails."""
  if world_size < 1:
    raise ValueError(f"--gpus must be >= 1, got {world_size}")
  if on_cuda(device) and world_size > torch.cuda.device_count():
    raise ValueError(f"--gpus {world_size} asked for, but torch sees {torch.cuda.device_count()} CUDA device(s)")
  import signal

  import torch.multiprocessing as mp

  ctx = mp.start_processes(_entry, args=(world_size, _free_port(), device, fn, args), nprocs=world_size, join=False)

  def forward(signum, frame):
    """The ranks sit in their own process groups (_entry), so a terminal's Ctrl-C and a SIGTERM to
    this process reach only here: each is passed on once to every rank, whose training finishes its
    iteration and saves on the first and aborts on the second, as a single process would."""
    for proc in ctx.processes:
      if proc.is_alive():
        os.kill(proc.pid, signum)

  old = {sig: signal.signal(sig, forward) for sig in (signal.SIGINT, signal.SIGTERM)}
  try:
    while not ctx.join(timeout=1.0, grace_period=60.0):  # a failed rank: the others get 60 s to end
      pass
  finally:
    for sig, handler in old.items():
      signal.signal(sig, handler)
