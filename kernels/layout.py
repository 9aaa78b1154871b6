"""Layouts: the named blocks of a per-world vector (an observation, the constraints c) and the Warp
struct of their offsets that a kernel reads them from.

A kernel never computes where a block starts: it takes a `wp.struct` whose fields are named after
the layout's blocks (`ObsOffsets.command`, `ConstraintOffsets.torque`) and `Layout.offsets(cls)`
fills it from the one Layout, so reordering or resizing the blocks cannot misplace a term.
"""

from __future__ import annotations

import dataclasses

import warp as wp

wp.set_module_options({"enable_backward": False})  # as every kernels/ module (its structs are forward only)


@dataclasses.dataclass(frozen=True)
class Block:
  """`size` consecutive elements named `name`."""

  name: str
  size: int


@dataclasses.dataclass(frozen=True)
class Term(Block):
  """A constraint's block: `hard` (CaT's p_max for every violation) or soft; `late` ones are ramped in
  over training (catwarp.cat.late_ramp)."""

  hard: bool = False
  late: bool = False


@dataclasses.dataclass(frozen=True)
class Layout:
  """Blocks in the order their elements appear along the vector's last axis."""

  terms: tuple[Block, ...]

  def __post_init__(self):
    names = [t.name for t in self.terms]
    if len(set(names)) != len(names):
      raise ValueError(f"Layout: block names repeat: {names}")
    if any(t.size < 0 for t in self.terms):
      raise ValueError(f"Layout: block sizes must be >= 0: {[(t.name, t.size) for t in self.terms]}")

  @property
  def size(self) -> int:
    return sum(t.size for t in self.terms)

  def offset(self, name: str) -> int:
    i = 0
    for t in self.terms:
      if t.name == name:
        return i
      i += t.size
    raise KeyError(name)

  def slices(self) -> dict[str, slice]:
    return {t.name: slice(self.offset(t.name), self.offset(t.name) + t.size) for t in self.terms}

  def __getitem__(self, name: str) -> slice:
    """The elements of block `name` (KeyError for a name not in the layout)."""
    return self.slices()[name]

  def reordered(self, names: list[str]) -> Layout:
    """The same blocks in the order of `names` (every name once): what a kernel must not care about."""
    by_name = {t.name: t for t in self.terms}
    if sorted(names) != sorted(by_name):
      raise ValueError(f"Layout.reordered: {names} is not an order of {list(by_name)}")
    return Layout(tuple(by_name[n] for n in names))

  def offsets(self, struct_type, partial: bool = False):
    """An instance of the wp.struct `struct_type` whose int fields hold each block's offset. Its
    fields must be exactly the layout's names, or with `partial` (a kernel that writes some blocks
    of a vector others fill too) a subset of them: a field the layout lacks, or a block a whole-vector
    kernel does not know, is an error here rather than a misplaced term."""
    fields = set(struct_type.vars)
    names = {t.name for t in self.terms}
    if not fields <= names or (not partial and fields != names):
      unknown = "" if partial else f", blocks the kernel does not know: {sorted(names - fields)}"
      raise ValueError(
        f"{struct_type.key} does not fit the layout {[t.name for t in self.terms]}: fields missing in the "
        f"layout: {sorted(fields - names)}{unknown}"
      )
    out = struct_type()
    for name in fields:
      setattr(out, name, self.offset(name))
    return out

  def __add__(self, other: Layout) -> Layout:
    """This layout's blocks, then other's (a critic's inputs after the actor's)."""
    return Layout(self.terms + other.terms)


def layout_of(*blocks: tuple[str, int]) -> Layout:
  """A Layout of plain blocks from (name, size) pairs, in order."""
  return Layout(tuple(Block(n, s) for n, s in blocks))


def make_struct(struct_type, **fields):
  """An instance of the wp.struct `struct_type` with every field given by name (a missing or an
  unknown field is an error, so a struct that gains a field cannot be launched half filled)."""
  missing, unknown = set(struct_type.vars) - set(fields), set(fields) - set(struct_type.vars)
  if missing or unknown:
    raise TypeError(f"{struct_type.key}: missing fields {sorted(missing)}, unknown fields {sorted(unknown)}")
  out = struct_type()
  for name, value in fields.items():
    setattr(out, name, value)
  return out
