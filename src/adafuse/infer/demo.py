"""``adafuse demo``: the whole pipeline on an embedded default, in a few minutes on a CPU.

1. Render a short 8-camera clip of a person among furniture occluders (``adafuse generate``, the
   ``occlusion-person`` rig), with ground truth.
2. Run the shipped SimpleBaseline backbone on every view, fuse with NoFuse / HeuristicFuse / ScoreFuse /
   AdaFuse (the shipped weight network) and RANSAC, triangulate (``adafuse evaluate``).
3. Print the 3D error of each method against the ground truth.
4. Use the clip as a user's own rig would be used: write the rig's calibration (Pose2Sim TOML) and one image
   folder per camera, and run ``adafuse infer --images`` on them (pretrained BlazePose backbone, person boxes from
   its detector, AdaFuse with the shipped weight network): 3D joints as JSON / NPZ / TRC / C3D, reprojection
   summary, overlays and a 3D plot; its error against the ground truth is printed too. This step needs the
   BlazePose model files (``adafuse models fetch``); without them it says so and the demo ends after step 3.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
from importlib import resources
from pathlib import Path

from adafuse.errors import AdafuseError
from adafuse.io.atomic import write_text_atomic

METHODS = ("nofuse", "heuristicfuse", "scorefuse", "ransac", "nofuse_weighted", "adafuse")


def shipped(name: str) -> Path:
    """The path of a file shipped under ``adafuse/assets`` (e.g. ``backbone-cpu/model.pt``)."""
    path = Path(str(resources.files("adafuse") / "assets" / name))
    if not path.is_file():
        raise AdafuseError(f"shipped file {name} is missing from this installation ({path}); reinstall adafuse")
    return path


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    parser.add_argument("--frames", type=int, default=24, help="frames to render (default 24)")
    parser.add_argument("--seed", type=int, default=1234, help="scene and motion seed (default 1234)")
    parser.add_argument("--body", choices=("mesh", "capsule"), default="mesh", help="body model (default mesh)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def _split_with_frames(data: Path) -> str:
    """The split holding most of the rendered frames (a short clip may fall in one split only)."""
    index = json.loads((data / "index.json").read_text())
    counts: dict[str, int] = {}
    for seq in index.get("sequences", []):
        counts[seq["split"]] = counts.get(seq["split"], 0) + int(seq["n_frames"])
    if not counts:
        raise AdafuseError(f"{data / 'index.json'} lists no sequences; was the clip rendered?")
    return max(sorted(counts), key=counts.get)


def main(args: argparse.Namespace) -> int:
    from adafuse.cli import main as cli

    out = Path(args.out)
    data, report = out / "data", out / "eval"
    backbone, weight_net = shipped("backbone-cpu/model.pt"), shipped("fusion-cpu/weight_net.pt")
    quiet = ["--no-progress"] if args.quiet else []
    print(f"adafuse demo: 1/4 rendering {args.frames} frames x 8 views with occluders into {data}")
    # rendered as the shipped backbone's training data was (config.data.LEGACY_RENDER): the newer look (left/right
    # marks, anti-aliasing, varied light) is for the backbone that issue 16 trains, and costs the shipped one ~20 %
    look = out / "render.toml"
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(look, '[render]\nmsaa = 0\nleft_right_marks = false\nlighting = "fixed"\n')
    rc = cli(["generate", "--out", str(data), "--frames", str(args.frames), "--seed", str(args.seed),
              "--body", args.body, "--config", str(look), *quiet])
    if rc:
        return rc
    split = _split_with_frames(data)
    print(f"adafuse demo: 2/4 backbone, the paper's five methods and a weighted-DLT NoFuse (a scene of seed "
          f"{args.seed}, not one of the training scenes)")
    with contextlib.redirect_stdout(io.StringIO()):  # its JSON summary; the table below says the same
        rc = cli(["evaluate", "--data", str(data), "--backbone", str(backbone), "--fusion", str(weight_net),
                  "--out", str(report), "--split", split, "--no-sweep", *(["--quiet"] if args.quiet else [])])
    if rc:
        return rc
    _write_calibration(data, out / "calibration.toml")
    results = json.loads((report / "results.json").read_text())
    print("adafuse demo: 3/4 results against the ground truth "
          f"({results['settings']['frames']} frames, {results['settings']['views']} views)")
    print(f"  {'method':<16} {'MPJPE mm':>9} {'PCKh@0.5 all':>13} {'PCKh@0.5 occluded':>18}")
    for name in METHODS:
        m = results["methods"].get(name)
        if m:
            print(f"  {name:<16} {_fmt(m.get('mpjpe_mm'), 1):>9} {_fmt(m.get('pckh_all'), 3):>13} "
                  f"{_fmt(m.get('pckh_occluded'), 3):>18}")
    print("  (MPJPE: protocol 1, mean over triangulated joints; PCKh@0.5 with the paper's head length of 2.5 % of the\n"
          "   box width, about 1 px on these 256 px images, so the report also gives PCKh at 1, 2 and 4 head lengths)")
    print(f"  report: {report / 'report.md'}  (JSON {report / 'results.json'}, plots {report}/*.png)")
    return _real_rig_step(data, split, out, args.quiet)


def _fmt(x, digits: int) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def _write_calibration(data: Path, path: Path) -> None:
    from adafuse.data.dataset import MultiViewDataset
    from adafuse.io.calibration import save_calibration

    split = _split_with_frames(data)
    cams = MultiViewDataset(data, split)[0]["cameras"]
    save_calibration(cams, path)


def _export_images(data: Path, split: str, folder: Path) -> tuple[list, "object"]:
    """One folder of images per camera (as a user's rig gives them); returns the samples' ground truth."""
    import shutil

    from adafuse.data.dataset import MultiViewDataset

    ds = MultiViewDataset(data, split)
    truth = []
    for i in range(len(ds)):
        rec = ds.record(i) if hasattr(ds, "record") else None
        sample = ds[i]
        frame_dir = data / "frames" / f"{int(sample['frame']):06d}"
        for name in sample["cameras"].names:
            dest = folder / name / f"{i:06d}.jpg"
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(frame_dir / f"{name}.jpg", dest)
        truth.append(sample["joints_world"])
        del rec
    import torch

    return truth, torch.stack(truth)


def _real_rig_step(data: Path, split: str, out: Path, quiet: bool) -> int:
    from adafuse.config.infer import InferConfig
    from adafuse.errors import MissingDependencyError
    from adafuse.infer.pipeline import InferenceInputs, run_inference

    print("adafuse demo: 4/4 the same clip as your own rig: calibration file + one image folder per camera -> "
          "adafuse infer (BlazePose + AdaFuse)")
    _, truth = _export_images(data, split, out / "images")
    try:
        result = run_inference(InferenceInputs(out / "calibration.toml", out / "infer", images=out / "images"),
                               InferConfig(joints="occlusion_person"), progress=not quiet, log=lambda m: None)
    except (MissingDependencyError, AdafuseError) as exc:
        print(f"  skipped: {exc}")
        return 0
    import numpy as np

    err = np.linalg.norm(result.joints_raw - truth.numpy(), axis=-1) * 1000
    print(f"  method {result.method}: {int(result.valid.sum())} of {result.valid.size} joints triangulated, "
          f"MPJPE {np.nanmean(err):.1f} mm against the ground truth")
    print(f"  same command on your rig: adafuse infer --calib {out / 'calibration.toml'} --images {out / 'images'} "
          f"--out {out / 'infer'}")
    for name, path in result.outputs.items():
        print(f"  {name}: {path}")
    return 0
