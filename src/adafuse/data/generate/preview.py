"""Contact sheets of generated frames: all views side by side, joints drawn (green visible, red occluded,
skeleton in grey), for checking a dataset by eye and for docs/dataset.md.

``python -m adafuse.data.generate.preview DATASET FRAME [FRAME ...] --out sheet.png``
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from adafuse.data.joints import OCCLUSION_PERSON_BONES


def frame_sheet(root: str | Path, frame: int, cols: int = 8, thumb: int | None = None) -> np.ndarray:
    """(H, W, 3) uint8 RGB sheet of all views of ``frame``; occluded joints as red crosses, visible green dots."""
    import cv2

    root = Path(root)
    ann = json.loads((root / "frames" / f"{frame:06d}" / "ann.json").read_text())
    tiles = []
    for v in ann["views"]:
        img = cv2.imread(str(root / v["image"]))
        j = np.asarray(v["joints_2d"], dtype=np.float64)
        box = np.asarray(v["box"], dtype=np.float64)
        if thumb:  # shrink first, then draw, so the marks stay crisp
            s = thumb / img.shape[1]
            img = cv2.resize(img, (thumb, int(round(img.shape[0] * s))), interpolation=cv2.INTER_AREA)
            j, box = (j + 0.5) * s - 0.5, (box + 0.5) * s - 0.5
        occ, inside = np.asarray(v["occluded"]), np.asarray(v["in_image"])
        for a, b in OCCLUSION_PERSON_BONES:
            if inside[a] and inside[b]:
                cv2.line(img, tuple(np.rint(j[a]).astype(int)), tuple(np.rint(j[b]).astype(int)), (200, 200, 200), 1,
                         cv2.LINE_AA)
        for k in range(len(j)):
            if not inside[k]:
                continue
            p = tuple(np.rint(j[k]).astype(int))
            if occ[k]:
                cv2.drawMarker(img, p, (0, 0, 255), cv2.MARKER_TILTED_CROSS, 6, 2)
            else:
                cv2.circle(img, p, 2, (0, 220, 0), -1)
        x0, y0, x1, y1 = np.rint(box).astype(int)
        cv2.rectangle(img, (x0, y0), (x1, y1), (255, 200, 0), 1)
        cv2.putText(img, f"{v['camera']['name']} occ {int(occ.sum())}", (3, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.35,
                    (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(img)
    rows = []
    for r in range(0, len(tiles), cols):
        row = tiles[r:r + cols]
        row += [np.zeros_like(tiles[0])] * (cols - len(row))
        rows.append(np.concatenate(row, 1))
    return cv2.cvtColor(np.concatenate(rows, 0), cv2.COLOR_BGR2RGB)


def main(argv: list[str] | None = None) -> int:
    import cv2

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("root")
    p.add_argument("frames", type=int, nargs="+")
    p.add_argument("--out", required=True)
    p.add_argument("--cols", type=int, default=8)
    p.add_argument("--thumb", type=int, default=None)
    a = p.parse_args(argv)
    sheet = np.concatenate([frame_sheet(a.root, f, a.cols, a.thumb) for f in a.frames], 0)
    cv2.imwrite(a.out, cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
