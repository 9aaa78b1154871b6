"""kernels/layout.py: a Layout places named blocks, fills the offset structs kernels read, and refuses
a struct that does not fit it; make_struct refuses a struct filled by half."""

import pytest
import warp as wp

from catwarp.kernels.layout import Layout, Term, layout_of, make_struct


@wp.struct
class ABC:
  a: int
  b: int
  c: int


@wp.struct
class Pair:
  lo: float
  hi: wp.array(dtype=float)


def test_offsets_follow_the_blocks_in_any_order():
  lay = layout_of(("a", 2), ("b", 3), ("c", 1))
  o = lay.offsets(ABC)
  assert (o.a, o.b, o.c) == (0, 2, 5) and lay.size == 6 and lay["b"] == slice(2, 5)
  again = lay.reordered(["c", "a", "b"])
  o = again.offsets(ABC)
  assert (o.c, o.a, o.b) == (0, 1, 3) and again["b"] == slice(3, 6) and again.size == 6
  both = layout_of(("a", 2)) + layout_of(("b", 1), ("c", 4))
  assert both.offsets(ABC).c == 3 and both.size == 7


def test_a_struct_that_does_not_fit_the_layout_is_refused():
  with pytest.raises(ValueError, match=r"blocks the kernel does not know: \['d'\]"):
    layout_of(("a", 1), ("b", 1), ("c", 1), ("d", 1)).offsets(ABC)
  with pytest.raises(ValueError, match=r"fields missing in the layout: \['c'\]"):
    layout_of(("a", 1), ("b", 1)).offsets(ABC)
  # a kernel that writes some blocks of a vector: a subset is enough, a field the layout lacks is not
  assert layout_of(("x", 4), ("a", 1), ("b", 1), ("c", 2)).offsets(ABC, partial=True).c == 6
  with pytest.raises(ValueError, match="fields missing"):
    layout_of(("a", 1), ("b", 1)).offsets(ABC, partial=True)


def test_layouts_refuse_repeated_names_and_bad_orders():
  with pytest.raises(ValueError, match="repeat"):
    Layout((Term("a", 1, hard=True), Term("a", 2)))
  with pytest.raises(ValueError, match="not an order"):
    layout_of(("a", 1), ("b", 1)).reordered(["a"])
  with pytest.raises(KeyError):
    layout_of(("a", 1)).offset("z")


def test_make_struct_needs_every_field_and_no_other():
  s = make_struct(Pair, lo=1.5, hi=wp.zeros(2, dtype=float, device="cpu"))
  assert s.lo == 1.5 and s.hi.shape == (2,)
  with pytest.raises(TypeError, match=r"missing fields \['hi'\]"):
    make_struct(Pair, lo=1.0)
  with pytest.raises(TypeError, match=r"unknown fields \['mid'\]"):
    make_struct(Pair, lo=1.0, hi=None, mid=2.0)
