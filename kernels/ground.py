"""The ground's height as a query: every kernel that measures a height above the ground (foot
clearance and swing apex, base height, the fall test, the spawn height) asks `ground_height`.

Flat ground for now, a plane at z = `Ground.height`; the rough-terrain issue adds a heightfield to
`Ground` and a branch to `ground_height`, and no caller changes.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})  # forward only: no adjoint code to compile

FLAT = wp.constant(0)


@wp.struct
class Ground:
  kind: int
  """FLAT."""
  height: float
  """Height of the flat ground, m."""


def flat_ground(height: float = 0.0) -> Ground:
  g = Ground()
  g.kind = FLAT
  g.height = height
  return g


@wp.func
def ground_height(ground: Ground, x: float, y: float) -> float:
  """Height (m) of the ground below the point (x, y)."""
  return ground.height
