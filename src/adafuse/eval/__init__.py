"""The paper's evaluation: every method on the same frames, metrics, analyses and the report.

- ``metrics``: pure metric functions (MPJPE per joint / mean over valid joints / the official masked-as-zero
  figure, PCKh with head = 2.5% of the box width, groupings by occluded views and by NoFuse error);
- ``accumulate``: per-frame accumulation over a dataset, summarised with ``metrics``;
- ``methods``: one contract (``run_method``) for NoFuse, HeuristicFuse, ScoreFuse, RANSAC and AdaFuse;
- ``cache``: backbone heatmaps cached once per dataset split and backbone (fusion training and every evaluation
  variant then cost fusion only);
- ``pseudo``: the ``gt-noisy`` pseudo-backbone (ground-truth Gaussians with occlusion-like failures; NOT a
  trained network, for running and testing the machinery);
- ``evaluate``: the analyses (error groups, camera-count sweep, ablation, generalisation, learned weights);
- ``report``: markdown, JSON and PNG plots; ``cli``: ``adafuse evaluate``;
- ``synthetic``: small synthetic frames and annotation files for tests and smoke runs.
"""
