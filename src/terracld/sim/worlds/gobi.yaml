# How the simulated gobi is scored (a terracld configuration fragment; DESIGN.md §8).
# Its ground is gravel and dirt, which the vehicle drives on: dirt is traversable here (the
# paper's RELLIS-3D table calls dirt non-traversable, which would score every driven cell
# wrong, docs/experiments.md). Rubble (beds of stones, rocks) stays non-traversable.
ground_truth:
  traversable: [grass, puddle, asphalt, concrete, dirt]
  risky: [bush, fence]
  ignored: [void]
