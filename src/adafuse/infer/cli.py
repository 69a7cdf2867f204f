"""``adafuse infer``: 3D poses from your own calibrated cameras (videos, images or 2D keypoints).

Examples::

    # OpenPose / Pose2Sim detections you already have (one JSON folder per camera)
    adafuse infer --calib Calib.qca.txt --keypoints pose/cam01_json pose/cam02_json ... --out out --fps 60
    # a folder with one sub-folder per camera works too, and --filter butterworth smooths as Pose2Sim does
    adafuse infer --calib Calib.qca.txt --keypoints pose --out out --fps 60 --filter butterworth
    # several people: every person seen consistently, one joints3d_person<ID>.trc / .c3d each
    adafuse infer --calib Calib.qca.txt --keypoints pose --out out --fps 60 --people auto
    # videos with the pretrained backbone
    adafuse infer --calib calib.toml --videos cam01.mp4 cam02.mp4 cam03.mp4 cam04.mp4 --out out
    # ... or with an RTMPose model from rtmlib, an ONNX export, an imported checkpoint (docs/backbones.md)
    adafuse infer --calib calib.toml --videos cam0*.mp4 --out out --backbone rtmpose-m_256x192.onnx
    # a Pose2Sim trial (pose/ and calibration/ found in it), or a whole session: one run per trial into out/<trial>
    adafuse infer --project S00_Demo_BatchSession --out out --fps 60
    # camera folders named otherwise than the calibrated cameras: say which is which
    adafuse infer --calib calib.toml --keypoints view_a view_b view_c --cameras view_a=cam1,view_b=cam2,view_c=cam3 ...

Input rules (docs/inputs.md; every one is checked before any work, a broken rule exits 2 with one line):
    frames     OpenPose files <prefix><frame><suffix>.json with one prefix/suffix per camera folder; a file with
               another name or a frame number given twice is an error naming it (never renumbered); Pose2Sim's
               del_*.json and *.json.old files are ignored; a person entry with no keypoints is skipped
    cameras    inputs are matched to calibrated cameras by name, else by camera number, else --cameras; never
               by sorted order
    numpy      NUMPY_LAYOUT
    --out      not inside an input; writable; an earlier run's outputs there are removed, any other file refuses
"""

from __future__ import annotations

import argparse
import json
import sys

from adafuse.config.infer import JOINT_SETS, METHODS, PERSON_SELECTIONS
from adafuse.io.keypoints import NUMPY_LAYOUT

__doc__ = __doc__.replace("NUMPY_LAYOUT", NUMPY_LAYOUT.replace("NumPy keypoints: ", ""))


def register(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = __doc__.split("Examples::", 1)[1]
    parser.add_argument("--calib", help="calibration file (Pose2Sim/anipose TOML, Qualisys .qca.txt, ...); "
                        "with --project or a Pose2Sim trial folder it is found there when not given")
    src = parser.add_argument_group("inputs (one of them; --videos may go with --keypoints as overlay background)")
    src.add_argument("--keypoints", nargs="+", metavar="DIR_OR_NPY",
                     help="OpenPose JSON folders (one per camera, or one folder of per-camera folders, or a Pose2Sim "
                     "trial folder) or .npy/.npz (layout below)")
    src.add_argument("--project", metavar="DIR", help="a Pose2Sim trial, or a session / participant folder of trials "
                     "(each trial's pose/, calibration and videos/ are found as Pose2Sim lays them out)")
    src.add_argument("--videos", nargs="+", metavar="VIDEO", help="one video per camera, synchronised")
    src.add_argument("--images", metavar="DIR", help="folder with one sub-folder of images per camera")
    parser.add_argument("--out", required=True, help="output folder (a session: one sub-folder per trial)")
    parser.add_argument("--cameras", metavar="IN=CAM,...", help="which calibrated camera each input is, e.g. "
                        "view_a=cam1,view_b=cam2 (inputs named by folder or file stem, less _json)")
    parser.add_argument("--config", help="TOML/YAML file with InferConfig keys (flags override it)")
    parser.add_argument("--method", choices=METHODS, help="3D method (default auto: adafuse if its weights are "
                        "available, else scorefuse). The paper's: adafuse, scorefuse, heuristicfuse, nofuse, ransac; "
                        "a robust stage after fusion: adafuse+ransac, scorefuse+ransac, adafuse+exclusion; what "
                        "other pipelines do: dlt (confidence-weighted DLT of the detections), pose2sim (Pose2Sim's "
                        "camera exclusion), nofuse_weighted")
    parser.add_argument("--refine", action="store_true", help="refine the 3D joints by minimising their reprojection "
                        "error in pixels (Huber loss, through the lens distortion) after triangulation")
    parser.add_argument("--swaps", action="store_true", help="undo left/right swaps per camera before fusion (a "
                        "camera's left/right pair is exchanged when that fits the other cameras much better); the "
                        "summary reports how often")
    parser.add_argument("--weights", help="AdaFuse weight-net checkpoint")
    parser.add_argument("--skeleton", help="skeleton of the keypoints: auto (default), BODY_25, BODY_25B, HALPE_26, "
                        "COCO_17, BLAZEPOSE, OCCLUSION_PERSON (already our 15 joints)")
    parser.add_argument("--joints", choices=JOINT_SETS, help="joints reconstructed from keypoints: input (every "
                        "keypoint of the input skeleton, default) or occlusion_person (the paper's 15)")
    parser.add_argument("--person", choices=PERSON_SELECTIONS, help="how people are found when a camera sees several: "
                        "multiview (default: association across views and tracking; see --people) or a per-view rule "
                        "(largest, confident, previous; one person)")
    parser.add_argument("--people", metavar="N|auto", help="people to reconstruct: 1 (default: the subject), N (the N "
                        "best by --person-select) or auto (every person seen consistently); one TRC/C3D per person")
    parser.add_argument("--person-select", dest="person_select", metavar="RULE",
                        help="who is kept when fewer are asked for than seen: auto (default: most camera-frames, "
                        "never a static bystander over a moving subject), views, largest, moving, or an ID")
    parser.add_argument("--min-confidence", dest="min_confidence", type=float, help="drop detections below (0.3)")
    parser.add_argument("--fps", type=float, help="frame rate (default: from the videos, else 30)")
    parser.add_argument("--frames", nargs=2, type=int, metavar=("FIRST", "LAST"), help="frame range, inclusive")
    parser.add_argument("--filter", choices=("none", "butterworth", "one_euro", "kalman"),
                        help="temporal filter (default none): butterworth (zero-lag low-pass as Pose2Sim, offline, "
                             "steady motion), one_euro (causal, adaptive: live use, jittery detections), kalman "
                             "(constant-velocity Kalman + RTS smoother: offline, bridges missing frames, no "
                             "ringing). Never applied across a gap longer than --interp-gap, a jump in frame "
                             "numbers or a pose jump faster than --max-speed: the run says where")
    parser.add_argument("--max-speed", dest="max_speed", type=float,
                        help="m/s: a faster median joint motion between frames breaks the filter (10)")
    parser.add_argument("--cutoff", type=float, help="Butterworth cut-off in Hz (6)")
    parser.add_argument("--interp-gap", dest="interp_gap", type=int, help="interpolate gaps up to N frames (10)")
    parser.add_argument("--triangulation-weights", dest="triangulation_weights", choices=("confidence", "usable"))
    parser.add_argument("--ransac-threshold", dest="ransac_threshold_px", type=float, help="RANSAC inlier px (20)")
    parser.add_argument("--world-up", dest="world_up", choices=("z", "y"), help="up axis of the calibration (z)")
    parser.add_argument("--heatmap-size", dest="heatmap_size", type=int, help="heatmap side for keypoints (64)")
    parser.add_argument("--batch-size", dest="batch_size", type=int, help="frames per fusion call (8)")
    parser.add_argument("--overlays", type=int, help="overlay images per camera (4; 0: none)")
    parser.add_argument("--overlay-video", dest="overlay_video", action="store_true", help="an overlay video per camera")
    parser.add_argument("--no-plot", dest="no_plot", action="store_true", help="skip the 3D plot")
    parser.add_argument("--backbone", metavar="NAME|FILE",
                        help="2D backbone for --videos / --images: blazepose (default), blazepose-lite|heavy, "
                        "simplebaseline, a .pt of `adafuse models import`, or an ONNX model (.onnx, mmdeploy "
                        "folder / .zip, a name in rtmlib's cache); see docs/backbones.md")
    parser.add_argument("--detector", metavar="NAME|FILE",
                        help="person detector for --videos / --images: blazepose (default) or a YOLOX / RTMDet ONNX "
                        "with its NMS (.onnx, mmdeploy folder / .zip, a name in rtmlib's cache)")
    parser.add_argument("--detector-every", dest="detector_every", type=int, help="re-detect persons every N frames")
    parser.add_argument("--device", help="torch device (cpu)")
    parser.add_argument("--seed", type=int, help="RANSAC seed")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def main(args: argparse.Namespace) -> int:
    from adafuse.errors import AdafuseError
    from adafuse.infer.outputs import format_summary
    from adafuse.infer.pipeline import config_from_args, run_inference

    runs, cfg = config_from_args(args)
    summaries = {}
    for name, inputs in runs:
        try:
            result = run_inference(inputs, cfg, progress=not args.quiet and not args.json)
        except AdafuseError as exc:
            if len(runs) > 1:
                raise AdafuseError(f"trial {name}: {exc}") from None
            raise
        summaries[name] = result.summary
        if not args.json:
            if len(runs) > 1:
                print(f"== trial {name}")
            print(format_summary(result.summary))
            print("outputs: " + ", ".join(f"{k} {v}" for k, v in result.outputs.items()))
    if args.json:
        print(json.dumps(summaries[runs[0][0]] if len(runs) == 1 else {"trials": summaries}, default=str))
    sys.stdout.flush()
    return 0
