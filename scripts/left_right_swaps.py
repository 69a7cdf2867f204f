"""How often a backbone's arg-max lands on the opposite side's joint, on a heatmap cache of `adafuse evaluate`.

    python scripts/left_right_swaps.py runs/exp/cache/op-default/val-model-815a29ef

Counts visible knees, ankles, elbows and wrists whose heatmap arg-max (mapped back to image pixels) lies closer to
the opposite side's true joint than to its own and more than 15 px from its own; prints one JSON object.
"""

from __future__ import annotations

import json
import sys

from adafuse.models.cache import load_cache
from adafuse.fusion import to_image
from adafuse.models.codec import argmax

PAIRS = {"knee": (2, 5), "ankle": (3, 6), "elbow": (10, 13), "wrist": (11, 14)}  # (right, left), OCCLUSION_PERSON


def main(path: str, min_error_px: float = 15.0) -> dict:
    cache = load_cache(path)
    counts = {k: [0, 0] for k in PAIRS}
    for b in cache.iter_batches(100):
        img = to_image(argmax(b.heatmaps.float())[0], b.affine)
        for name, (r, l) in PAIRS.items():
            for own, opp in ((r, l), (l, r)):
                e_own = (img[..., own, :] - b.joints_2d[..., own, :]).norm(dim=-1)
                e_opp = (img[..., own, :] - b.joints_2d[..., opp, :]).norm(dim=-1)
                vis = b.visible[..., own]
                counts[name][0] += int(((e_opp < e_own) & (e_own > min_error_px) & vis).sum())
                counts[name][1] += int(vis.sum())
    return {"cache": path, "swapped_fraction": {k: round(a / max(n, 1), 4) for k, (a, n) in counts.items()},
            "visible": {k: n for k, (_, n) in counts.items()}}


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1])))
