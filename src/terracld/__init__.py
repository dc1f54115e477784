"""terracld: self-supervised off-road traversability by contrastive label disambiguation.

The package is layered like the pipeline of the paper (Xue et al.):

- ``terracld.data``: dataset readers (RELLIS-3D, SemanticKITTI), frames, ontologies.
- ``terracld.sim``: a procedural off-road world and LiDAR simulator writing RELLIS-3D.
- ``terracld.mapping``: the spatial-temporal terrain model and the feature map F_t (III-A).
- ``terracld.labels``: positive cells from the wheels' tracks, patches and windows (III-B).
- ``terracld.model``: the LW-Transformer and the CNN encoders of the ablation (III-C).
- ``terracld.learning``: prototype-based contrastive label disambiguation (III-D).
- ``terracld.evaluation``: ground truth, PA / mIoU, reports (IV).
- ``terracld.cli``: the ``terracld`` command.

Algorithm modules are pure (arrays in, arrays out); I/O, progress and configuration live in
runners and the CLI.
"""

__version__ = "0.1.0"
