"""``adafuse calib``: convert and inspect calibration files.

    adafuse calib convert IN OUT     e.g. Calib.qca.txt -> calib.toml, calib.toml -> easymocap_folder/
    adafuse calib show FILE [--json]

Formats: Pose2Sim/anipose .toml, EasyMocap intri.yml/extri.yml (or their folder), Qualisys .qca.txt (read only),
official AdaFuse/Human3.6M .json dicts. See ``adafuse.io.calibration``.
"""

from __future__ import annotations

import argparse
import json

from adafuse.io.calibration import FORMATS, describe, load_calibration, save_calibration


def register(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="calib_command", metavar="ACTION", required=True)
    conv = sub.add_parser("convert", help="convert a calibration file to another format (chosen by OUT's name)")
    conv.add_argument("input", help="input file (or EasyMocap folder)")
    conv.add_argument("output", help="output: .toml, .json, intri.yml/extri.yml or a folder (EasyMocap)")
    conv.add_argument(
        "--from", dest="from_format", choices=FORMATS, default=None, help="input format (default: detect)"
    )
    show = sub.add_parser("show", help="print the cameras of a calibration file")
    show.add_argument("file", help="calibration file (or EasyMocap folder)")
    show.add_argument(
        "--from", dest="from_format", choices=FORMATS, default=None, help="input format (default: detect)"
    )
    show.add_argument("--json", action="store_true", help="print the cameras as JSON (K, R, t, dist, size, names)")


def main(args: argparse.Namespace) -> int:
    if args.calib_command == "convert":
        cams = load_calibration(args.input, args.from_format)
        save_calibration(cams, args.output)
        print(f"wrote {len(cams)} cameras ({', '.join(cams.names)}) to {args.output}")
        return 0
    cams = load_calibration(args.file, args.from_format)
    if args.json:
        print(
            json.dumps(
                {
                    "names": list(cams.names),
                    "K": cams.K.tolist(),
                    "R": cams.R.tolist(),
                    "t": cams.t.tolist(),
                    "dist": cams.dist.tolist(),
                    "size": cams.size.tolist(),
                    "centers": cams.centers().tolist(),
                }
            )
        )
    else:
        print(describe(cams))
    return 0
