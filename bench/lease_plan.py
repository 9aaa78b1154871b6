"""The staging calls of a GPU lease, each checked against what one `run` call may carry.

  python bench/lease_plan.py --with .whl/kcache:kc --with .whl/box_1224b:ck \\
      --job 'PHASES="box" BOX_S=2000 BOX_ARGS="--run.resume /tmp/stage/ck/model.pt"'

A call carries the work tree (tracked files and untracked ones git does not ignore) and the paths
named in its carry, 64 MiB in all (checked here with 1 MiB of margin: LIMIT). The staged chunks
(`.whl/g1` ... `.whl/gN`, bench/stage_gpu.sh) go one a call. The prebuilt Warp binaries
(`.whl/pc`, laid down under /tmp/stage/pc) and then each `--with SRC:DEST` (a folder whose files
the job finds under /tmp/stage/DEST: `kc` for the packed caches, `ck` for a checkpoint to resume)
join the first call they fit in, else a call of their own before the last: a tree that grew past
the room beside the first chunk moves them on.
The last call unpacks and starts `bench/lease_job.sh` with `--job`'s variables. Prints, per call,
the carry list (JSON, as `run` takes it), the bytes against the limit and the command; exit 2 with
one line naming the option when something fits no call.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import subprocess
import sys

LIMIT = 63 * 1024 * 1024
"""What a call may carry, with 1 MiB of margin under the 64 MiB (as bench/stage_gpu.sh keeps): on
2026-12-25 a call this script put at 66.6 MB (0.5 MB under 64 MiB) was refused as over the limit, one at
65.6 MB had gone through."""


def folder_bytes(path: pathlib.Path) -> int:
  return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


def tree_bytes(root: pathlib.Path) -> int:
  """What a call carries of the work tree: tracked files and untracked ones that git does not ignore."""
  out = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=root,
                       capture_output=True, check=True).stdout  # fmt: skip
  return sum((root / name).stat().st_size for name in out.decode().split("\0") if name and (root / name).is_file())


def chunks(whl: pathlib.Path, prefix: str) -> list[pathlib.Path]:
  found = [p for p in whl.glob(f"{prefix}[0-9]*") if p.is_dir() and p.name[len(prefix) :].isdigit()]
  return sorted(found, key=lambda p: int(p.name[len(prefix) :]))


def plan(root: pathlib.Path, whl: pathlib.Path, extras: list[tuple[str, str]], job: str, prefix: str = "g",
         limit: int = LIMIT) -> list[dict]:  # fmt: skip
  """The calls in order, each {"carry": [...], "bytes": n, "command": "..."}. Raises ValueError
  naming the option when a part fits no call."""
  tree = tree_bytes(root)
  parts = chunks(whl, prefix)
  if not parts:
    raise ValueError(f"--whl {whl} holds no staged chunks {prefix}1, {prefix}2, ... (bench/stage_gpu.sh)")
  rel = lambda p: str(pathlib.Path(p).relative_to(root)) if pathlib.Path(p).is_absolute() else str(p)  # noqa: E731
  calls = [{"carry": [rel(c)], "bytes": tree + folder_bytes(c), "steps": [f"cp {rel(c)}/* /tmp/stage/"]} for c in parts]
  pc = whl / "pc"
  # the prebuilt binaries first, as an extra: beside the first chunk with room for them
  parts_beside = ([("--whl: " + rel(pc), rel(pc), "pc")] if pc.is_dir() else []) + [
    (f"--with {src}:{dest}", src, dest) for src, dest in extras
  ]
  for flag, src, dest in parts_beside:
    path = root / src
    if not path.is_dir():
      raise ValueError(f"{flag}: {src} is not a folder")
    size = folder_bytes(path)
    home = next((c for c in calls if c["bytes"] + size <= limit), None)
    if home is None:
      if tree + size > limit:
        raise ValueError(f"{flag}: {size} bytes beside the tree's {tree} are over the {limit} a call carries")
      home = {"carry": [], "bytes": tree, "steps": []}
      calls.insert(len(calls) - 1, home)
    home["carry"].append(src)
    home["bytes"] += size
    home["steps"] += [f"mkdir -p /tmp/stage/{dest}", f"cp {src}/* /tmp/stage/{dest}/"]
  for c in calls:
    if c["bytes"] > limit:
      raise ValueError(
        f"--whl: {c['carry'][0]} with the tree is {c['bytes']} bytes, over {limit}: restage (bench/restage.sh)"
      )
  # a fresh machine has no /tmp/stage: the first call makes it (where .whl/pc did not fit beside the
  # first chunk, that call's `cp` alone found no folder to copy into)
  calls[0]["steps"].insert(0, "mkdir -p /tmp/stage")
  calls[-1]["steps"] += [
    "bash bench/gpu_unpack.sh > /tmp/unpack.log 2>&1; tail -2 /tmp/unpack.log; "
    f"cd /tmp/repo && {job} setsid nohup bash bench/lease_job.sh > /tmp/job.log 2>&1 & sleep 5; tail -3 /tmp/job.log"
  ]
  return [{"carry": c["carry"], "bytes": c["bytes"], "command": " && ".join(c["steps"])} for c in calls]


def parse(argv: list[str] | None):
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("--whl", type=pathlib.Path, default=pathlib.Path(".whl"))
  p.add_argument("--prefix", default="g", help="the chunks' prefix (bench/stage_gpu.sh's STAGE_PREFIX)")
  p.add_argument("--with", dest="extras", action="append", default=[], metavar="SRC:DEST",
                 help="a folder to carry, laid down under /tmp/stage/DEST (kc: packed caches, ck: a checkpoint)")  # fmt: skip
  p.add_argument("--job", default='PHASES="box"', help="the variables lease_job.sh starts with")
  p.add_argument("--limit-bytes", type=int, default=LIMIT, help=argparse.SUPPRESS)
  args = p.parse_args(argv)
  extras = []
  for item in args.extras:
    src, sep, dest = item.partition(":")
    if not sep or not src or not dest or "/" in dest:
      p.error(f"--with {item}: give SRC:DEST, DEST one folder name under /tmp/stage (kc, ck)")
    extras.append((src, dest))
  return args, extras


def main(argv: list[str] | None = None) -> int:
  args, extras = parse(argv)
  root = pathlib.Path.cwd()
  try:
    calls = plan(root, root / args.whl, extras, args.job, args.prefix, args.limit_bytes)
  except ValueError as e:
    print(f"lease_plan: {e}", file=sys.stderr)
    return 2
  for i, c in enumerate(calls, 1):
    print(f"call {i}: carry {json.dumps(c['carry'])} ({c['bytes'] / 1e6:.1f} of {args.limit_bytes / 1e6:.1f} MB)")
    print(f"  {c['command']}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
