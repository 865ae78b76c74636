"""The ``cuetrack`` command line: a thin layer over the public API.

    cuetrack demo                      synthesise a sequence, track it, show the result
    cuetrack synth PRESET --out SEQ    write a synthetic sequence with ground truth
    cuetrack track SEQ --out RUN       track a sequence folder, RBOT folder or video
    cuetrack eval RUN SEQ              errors against ground truth, report and plot
    cuetrack bench ...                 the paper's experiments and the RBOT protocol
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from cuetrack import __version__
from cuetrack.errors import CuetrackError


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = text.lower().split("x")
        w, h = int(w), int(h)
        if w <= 0 or h <= 0:
            raise ValueError
        return w, h
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT such as 640x480, got {text!r}") from None


def _frame_range(text: str) -> tuple[int | None, int | None]:
    try:
        a, b = text.split(":")
        return (int(a) if a else None, int(b) if b else None)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected A:B such as 0:100, got {text!r}") from None


def _folder(text: str) -> Path:
    """An output folder: new or an existing folder, not a file."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"expected a folder, got the existing file {text!r}")
    return path


def _count(minimum: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < minimum:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {text!r}")
        return value

    return parse


def _bop_object(text: str) -> str:
    """A BOP object: ``ID`` or ``ID:INSTANCE``."""
    from cuetrack.errors import InputError
    from cuetrack.io.bop import parse_object

    try:
        parse_object(text)
    except InputError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def _number(low: float, high: float = math.inf, *, low_open: bool = False):
    """A finite float in [low, high] (or (low, high] with ``low_open``)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and (value > low if low_open else value >= low) and value <= high):
            bounds = f"{'(' if low_open else '['}{low:g}, {high:g}]"
            raise argparse.ArgumentTypeError(f"expected a finite number in {bounds}, got {text!r}")
        return value

    return parse


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cuetrack",
        description="Track the 3D pose of a known rigid or articulated object through calibrated video "
        "by combining region (level-set contour) and motion (optical flow, SIFT) cues.",
    )
    parser.add_argument("--version", action="version", version=f"cuetrack {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    demo = sub.add_parser("demo", help="synthesise a sequence, track it with all cues, write overlays and an error plot")
    demo.add_argument("--out", type=_folder, default=Path("cuetrack-demo"), help="output folder (default: ./cuetrack-demo)")
    demo.add_argument("--frames", type=_count(2), default=None, help="number of frames (default: the preset's)")
    demo.add_argument("--preset", default="teabox-fast", help="synthetic preset to track (default: teabox-fast)")
    demo.add_argument("--size", type=_size, default=None, metavar="WxH", help="image size (default: the preset's)")

    synth = sub.add_parser("synth", help="write a synthetic sequence with ground truth")
    synth.add_argument("preset", nargs="?", help="preset name (see --list)")
    synth.add_argument("--list", action="store_true", help="list the presets and exit")
    synth.add_argument("--out", type=_folder, help="sequence folder to write")
    synth.add_argument("--seed", type=_count(0), default=0)
    synth.add_argument("--frames", type=int, default=None, help="number of frames (before --every)")
    synth.add_argument("--noise", type=_number(0.0), default=None, metavar="SIGMA", help="Gaussian noise, 0-255 scale")
    synth.add_argument("--uniform-noise", type=_number(0.0, 1.0), default=None, metavar="FRACTION",
                       help="fraction of pixels replaced by uniform random values, e.g. 0.5")
    synth.add_argument("--blur", type=_number(0.0), default=None, metavar="SIGMA", help="Gaussian blur in pixels")
    synth.add_argument("--motion-blur", type=_number(0.0, 1.0), default=0.0, metavar="SHUTTER",
                       help="motion blur: the fraction of the frame interval the shutter is open, e.g. 0.5 "
                       "(sub-frames rendered along the motion and averaged)")
    synth.add_argument("--motion-blur-samples", type=_count(0), default=0, metavar="N",
                       help="sub-frames per motion-blurred frame, odd (default 0: as many as keep the "
                       "fastest vertex within 1 px from one to the next)")
    synth.add_argument("--jpeg", type=_count(1), default=0, metavar="QUALITY",
                       help="pass the images through JPEG compression at this quality (1-100)")
    synth.add_argument("--every", type=int, default=1, metavar="K", help="keep every K-th frame (frame-rate subsampling)")
    synth.add_argument("--size", type=_size, default=None, metavar="WxH", help="image size, e.g. 640x480")
    synth.add_argument("--object", default=None, metavar="NAME|MESH",
                       help="rbot-style only: the object, a shipped one (spot, tea_box, teapot, toy_car, puncher, "
                       "teapot_plain) or a mesh file of your own (centred, longest side scaled to 15 cm)")
    synth.add_argument("--rbot", type=_folder, default=None, metavar="DIR", help="also write the sequence in RBOT's layout")
    synth.add_argument("--bop", type=_folder, default=None, metavar="DIR",
                       help="also write camera 0 of a rigid sequence as a BOP dataset (models/, test/000000/; "
                       "the rbot-style set: a scene per variant)")

    track = sub.add_parser("track", help="track a sequence folder, an RBOT folder, a BOP scene, an image folder or a video")
    track.add_argument("sequence", type=Path, nargs="?",
                       help="sequence folder, RBOT object folder, BOP scene folder, image folder or video file")
    track.add_argument("--out", type=_folder, default=None, help="run folder to write (required)")
    track.add_argument("--config", type=Path, default=None, help="YAML config file (see `cuetrack track --print-config`)")
    track.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="override a config key, e.g. --set flow.smoothness_weight=400")
    track.add_argument("--print-config", action="store_true", help="print the full default config as YAML and exit")
    track.add_argument("--cues", default=None, help="comma list of region, flow, sift (default: all)")
    track.add_argument("--no-occlusion", action="store_true", help="disable occlusion detection")
    track.add_argument("--refine-initial", action="store_true",
                       help="refine a rough initial pose on the first frame (region cue, coarse to fine) before tracking")
    track.add_argument("--frames", type=_frame_range, default=None, metavar="A:B", help="frame range to track")
    track.add_argument("--cameras", default=None, help="comma list of camera names to use")
    track.add_argument("--reset-on-failure", action="store_true",
                       help="RBOT protocol: after a frame with error > 5 cm or 5 deg, restart from ground truth")
    track.add_argument("--known-objects", action="store_true",
                       help="also track the sequence's known objects (occluders whose model and poses "
                            "sequence.json names; RBOT d_occlusion: its squirrel), each hiding what it "
                            "covers of the others")
    track.add_argument("--resume", action="store_true", help="continue an interrupted run")
    track.add_argument("--no-overlays", action="store_true", help="do not write overlay images")
    track.add_argument("--video", action="store_true", help="also write an overlay video (mp4)")
    track.add_argument("--camera-file", type=Path, default=None, help="cameras.json or RBOT camera_calibration.txt")
    track.add_argument("--model", type=Path, default=None, help="mesh file (with skeleton.json beside it if articulated)")
    track.add_argument("--model-scale", type=_number(0.0, low_open=True), default=None,
                       help="scale of the --model mesh file, e.g. 0.001 for mm (default 1; BOP scenes 0.001)")
    track.add_argument("--initial-pose", type=Path, default=None,
                       help="JSON/JSONL with T_world_object (4x4) [and joints], or a text file with 16 or 12 numbers")
    track.add_argument("--object", type=_bop_object, default=None, metavar="ID[:K]",
                       help="BOP scene: the obj_id to track, K-th instance from 0 (default: the scene's only object)")
    track.add_argument("--quiet", action="store_true", help="no progress bar")

    evaluate = sub.add_parser("eval", help="errors of a run against a sequence's ground truth")
    evaluate.add_argument("run", type=Path)
    evaluate.add_argument("sequence", type=Path)
    evaluate.add_argument("--out", type=_folder, default=None, help="report folder (default: the run folder)")
    evaluate.add_argument("--object", type=_bop_object, default=None, metavar="ID[:K]",
                          help="BOP scene: the obj_id tracked, K-th instance from 0 (default: the scene's only object)")

    bench = sub.add_parser("bench", help="run the paper's experiments, the RBOT protocol or BOP scenes")
    bench.add_argument("--suite", default="paper", choices=["paper", "rbot", "bop"])
    bench.add_argument("--quick", action="store_true", help="small sizes and few frames (minutes)")
    bench.add_argument("--out", type=_folder, default=Path("cuetrack-bench"))
    bench.add_argument("--data", type=Path, default=None,
                       help="RBOT dataset folder (rbot suite), BOP dataset root, split or scene (bop suite)")
    bench.add_argument(
        "--workers",
        type=int,
        default=None,
        help="worker processes, one run each (default: one per core when Dask is installed, else 1)",
    )
    bench.add_argument("--scheduler", default=None, metavar="ADDRESS", help="Dask scheduler address")
    bench.add_argument("--objects", default=None, metavar="NAMES",
                       help="rbot suite on the synthetic set: comma list of its objects, shipped names or mesh "
                       "files of your own (default: spot, tea_box, teapot, toy_car)")
    bench.add_argument("--degrade", action="append", default=[], metavar="KEY=VALUE",
                       help="rbot suite on the synthetic set: write it with this image degradation or "
                       "option (repeatable): motion_blur (shutter fraction), motion_blur_samples, "
                       "jpeg_quality, noise, uniform_noise, blur, every")
    bench.add_argument("--size", type=_size, default=None, metavar="WxH",
                       help="rbot suite on the synthetic set: its image size (default 640x512; "
                       "320x256 shows the objects at half their size)")
    bench.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="tracker config override for every run, as in `cuetrack track --set` (repeatable)",
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        if args.command == "demo":
            from cuetrack.demo import run_demo

            return run_demo(args.out, preset=args.preset, frames=args.frames, size=args.size)
        if args.command == "synth":
            return _synth(args, parser)
        if args.command == "track":
            from cuetrack.tracking.run import track_command

            if not args.print_config and (args.sequence is None or args.out is None):
                parser.error("track: expected a SEQUENCE and --out RUN (or --print-config)")

            return track_command(args)
        if args.command == "eval":
            from cuetrack.eval import evaluate_run, write_report
            from cuetrack.eval.report import markdown_summary

            evaluation = evaluate_run(args.run, args.sequence, object_id=args.object)
            paths = write_report(evaluation, args.out or args.run)
            print(markdown_summary(evaluation))
            for p in paths.values():
                print(f"wrote {p}")
            return 0
        if args.command == "bench":
            from cuetrack.eval.bench import bench_command

            return bench_command(args)
    except CuetrackError as exc:
        print(f"cuetrack: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        # a file or folder the command could not create, write or read
        where = f" {exc.filename}" if exc.filename else ""
        print(f"cuetrack: error: cannot use{where}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("cuetrack: interrupted; finished results are kept", file=sys.stderr)
        return 130
    parser.error(f"unknown command {args.command}")
    return 2


def _synth(args, parser) -> int:
    from cuetrack.synth import list_presets, write_preset

    if args.list:
        for name, description in list_presets():
            print(f"{name:20s} {description}")
        return 0
    if not args.preset or args.out is None:
        parser.error("synth needs PRESET and --out SEQ (or --list)")
    out = write_preset(
        args.preset, args.out, seed=args.seed, frames=args.frames, noise=args.noise,
        uniform_noise=args.uniform_noise, every=args.every, size=args.size, blur=args.blur,
        object_name=args.object, motion_blur=args.motion_blur,
        motion_blur_samples=args.motion_blur_samples, jpeg_quality=args.jpeg,
    )
    print(f"wrote {out}")
    if args.rbot is not None:
        from cuetrack.io.rbot import export_rbot

        print(f"wrote {export_rbot(out, args.rbot)}")
    if args.bop is not None:
        from cuetrack.io.bop import export_bop

        print(f"wrote {export_bop(out, args.bop)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
