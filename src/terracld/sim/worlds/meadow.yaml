# How the simulated meadow is scored (a terracld configuration fragment; DESIGN.md §8).
# The paper's RELLIS-3D table: a cell whose points are all in `traversable` is traversable,
# all in `risky` risky, anything else non-traversable; `ignored` points are dropped.
ground_truth:
  traversable: [grass, puddle, asphalt, concrete]
  risky: [bush, fence]
  ignored: [void]
