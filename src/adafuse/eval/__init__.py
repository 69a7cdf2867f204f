"""The paper's evaluation: every method on the same frames, metrics, analyses and the report.

- ``metrics``: pure metric functions (MPJPE per joint / mean over valid joints / the official masked-as-zero
  figure, PCKh with head = 2.5% of the box width, groupings by occluded views and by NoFuse error);
- ``accumulate``: per-frame accumulation over a dataset, summarised with ``metrics``;
- every method runs through the reconstruction engine (``adafuse.engine``), on heatmaps cached by
  ``adafuse.models.cache`` (the ``gt-noisy`` pseudo-backbone: ``adafuse.models.pseudo``);
- ``evaluate``: the analyses (error groups, camera-count sweep, ablation, generalisation, learned weights);
- ``report``: markdown, JSON and PNG plots; ``cli``: ``adafuse evaluate``;
- ``synthetic``: small synthetic frames and annotation files for tests and smoke runs.
"""
