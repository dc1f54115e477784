# How the simulated gobi is scored (a terracld configuration fragment; docs/design.md §8).
# Its ground is gravel and dirt, which the vehicle drives on: dirt is traversable here (the
# paper's RELLIS-3D table calls dirt non-traversable, which would score every driven cell
# wrong; docs/experiments.md, "The data each choice was made on"). Rubble (beds of stones,
# rocks) stays non-traversable.
ground_truth:
  traversable: [grass, puddle, asphalt, concrete, dirt]
  risky: [bush, fence]
  ignored: [void]
# The simulator writes its poses in a level world frame: never "level" it. A route along a
# hillside tilts the drive's mean up vector (12–16° on the hills), which data.level_world=auto
# would take for a tilted frame and rotate the whole world.
data:
  level_world: never
