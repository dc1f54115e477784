# How the simulated hills are scored (a terracld configuration fragment; docs/design.md §8).
# Grass and bare earth (dirt) on slopes the platform climbs are traversable; bushes risky;
# trees, logs, rocks and the scree of hillsides too steep for grass (class rubble, steeper
# than the style's scree_slope, 0.38 rad, past the default vehicle.max_slope 0.35 rad) are
# non-traversable.
ground_truth:
  traversable: [grass, puddle, asphalt, concrete, dirt]
  risky: [bush, fence]
  ignored: [void]
# The simulator writes its poses in a level world frame: never "level" it. A route along a
# hillside tilts the drive's mean up vector (12–16° on the hills), which data.level_world=auto
# would take for a tilted frame and rotate the whole world.
data:
  level_world: never
