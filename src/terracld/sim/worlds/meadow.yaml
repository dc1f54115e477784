# How the simulated meadow is scored (a terracld configuration fragment; docs/design.md §8).
# The paper's RELLIS-3D table: a cell whose points are all in `traversable` is traversable,
# all in `risky` risky, anything else non-traversable; `ignored` points are dropped.
ground_truth:
  traversable: [grass, puddle, asphalt, concrete]
  risky: [bush, fence]
  ignored: [void]
# The simulator writes its poses in a level world frame: never "level" it. A route along a
# hillside tilts the drive's mean up vector (12–16° on the hills), which data.level_world=auto
# would take for a tilted frame and rotate the whole world.
data:
  level_world: never
