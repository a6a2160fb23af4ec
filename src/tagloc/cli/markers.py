"""``tagloc markers generate|detect|survey|check``: marker sheets, detection, survey and database check."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from tagloc.errors import ConfigError, InputError

PAPER_MM = {"a4": (210.0, 297.0), "a3": (297.0, 420.0), "letter": (215.9, 279.4)}


def register(subparsers) -> None:
    parser = subparsers.add_parser("markers", help="print marker sheets; detect markers in images")
    sub = parser.add_subparsers(dest="markers_command", metavar="ACTION", required=True)

    gen = sub.add_parser("generate", help="write every marker of a database at true size (PDF or PNG)")
    gen.add_argument("--db", default="cedri", help="marker database YAML or builtin name (default: cedri)")
    gen.add_argument("--out", required=True, help="output .pdf (one page per marker) or .png (one file per marker)")
    gen.add_argument(
        "--paper", choices=[*PAPER_MM, "fit"], default="a3", help="page size (default a3; fit = marker + margin)"
    )
    gen.add_argument("--dpi", type=int, default=300, help="PNG resolution [dots per inch] (default 300)")
    gen.add_argument("--force", action="store_true", help="overwrite existing output files")
    gen.set_defaults(func=_generate)

    det = sub.add_parser("detect", help="detect markers, their poses and the robot pose in images")
    det.add_argument(
        "images",
        nargs="+",
        metavar="IMAGE",
        help="image files, or one recording (ROS 1/2 bag, MCAP): every frame of its image topic",
    )
    det.add_argument(
        "--camera",
        help="ROS camera_info YAML, OpenCV calibration, or preset name "
        "(required for image files; default for a recording: its camera_info)",
    )
    det.add_argument("--image-topic", help="recording: the image topic (default: found by type)")
    det.add_argument("--db", help="marker database YAML or builtin name (enables gating and the robot pose)")
    det.add_argument("--dictionary", help="marker dictionary (default: the database's, else DICT_APRILTAG_36h11)")
    det.add_argument("--size", type=float, default=0.20, help="marker side [m] for markers not in the database")
    det.add_argument(
        "--camera-in-base",
        type=float,
        nargs=6,
        metavar=("X", "Y", "Z", "ROLL", "PITCH", "YAW"),
        help="optical frame in base_link: metres and degrees (default 0 0 0.3 0 0 0: straight up)",
    )
    det.add_argument(
        "--solver", choices=["planar", "ippe"], default="planar", help="robot-pose solver (default planar)"
    )
    det.add_argument("--json", action="store_true", help="print one JSON list (one object per image)")
    det.set_defaults(func=_detect)

    sur = sub.add_parser("survey", help="every marker's pose (and the camera tilt) from a run")
    _run_arguments(sur)
    sur.add_argument("--out", required=True, help="marker database .yaml, or fiducial_slam map .txt")
    sur.add_argument(
        "--anchor",
        action="append",
        default=[],
        metavar="ID=X,Y,Z,ROLL,PITCH,YAW",
        help="a marker with a known pose (metres, degrees); repeat for several",
    )
    sur.add_argument("--anchors", help="marker database YAML of markers with known poses (a partial database)")
    sur.add_argument(
        "--origin",
        choices=["first", "poses"],
        default=None,
        help="without anchors: first = the first marker seen is the origin; poses = keep the poses' frame "
        "[poses for a tagloc map folder whose graph held the markers (already in the marker frame), else first]",
    )
    sur.add_argument("--force", action="store_true", help="overwrite --out")
    sur.set_defaults(func=_survey)

    chk = sub.add_parser("check", help="compare a marker database with what a run saw (exit 0 if all ok)")
    chk.add_argument("database", metavar="DB", help="marker database YAML (in the frame of the run's poses)")
    _run_arguments(chk)
    chk.add_argument("--sigma-xyz", type=float, default=0.02, help="database accuracy per axis [m] (default 0.02)")
    chk.add_argument("--sigma-yaw", type=float, default=1.0, help="database yaw accuracy [deg] (default 1)")
    chk.set_defaults(func=_check)


def _generate(args) -> int:
    from tagloc.markers.database import load_marker_db

    db = load_marker_db(args.db)
    out = Path(args.out)
    if out.suffix.lower() not in (".pdf", ".png"):
        raise ConfigError(f"--out {out}: expected a .pdf or .png file name")
    written = write_marker_sheets(db, out, args.paper, args.dpi, args.force)
    print(f"wrote {len(written)} file(s): {', '.join(map(str, written[:3]))}{' ...' if len(written) > 3 else ''}")
    return 0


def marker_image(marker, pixels_per_cell: int = 20):
    """Marker texture (uint8) with a one-cell white quiet zone, as rendered by the simulator."""
    import cv2

    from tagloc.markers.dictionaries import get_dictionary, marker_cells

    cells = marker_cells(marker.dictionary)
    img = cv2.aruco.generateImageMarker(get_dictionary(marker.dictionary), marker.id, cells * pixels_per_cell, 1)
    return cv2.copyMakeBorder(img, *(4 * [pixels_per_cell]), cv2.BORDER_CONSTANT, value=255), cells


def write_marker_sheets(db, out: Path, paper: str, dpi: int, force: bool) -> list[Path]:
    """One page (PDF) or file (PNG) per marker at true size with its id and a 100 mm scale bar.

    Every file is written atomically: the PDF is built in a temporary file beside ``out`` and
    renamed over it once its last page is in, so a failure (a marker that does not fit the paper)
    or an interruption leaves the old file, or none, never a shorter one.
    """
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt
    from matplotlib.backends.backend_pdf import PdfPages

    from tagloc.atomic import atomic_path, save_figure_atomic

    pdf = out.suffix.lower() == ".pdf"
    targets = [out] if pdf else [out.with_name(f"{out.stem}_{m.id:03d}{out.suffix}") for m in db]
    existing = [p for p in targets if p.exists()]
    if existing and not force:
        raise InputError(f"{existing[0]} exists (use --force to overwrite)")
    if pdf:
        with atomic_path(out) as tmp, PdfPages(tmp) as pages:
            for marker in db:
                fig = _sheet(plt, marker, paper)
                pages.savefig(fig)
                plt.close(fig)
    else:
        for marker, target in zip(db, targets, strict=True):
            fig = _sheet(plt, marker, paper)
            save_figure_atomic(fig, target, dpi=dpi)
            plt.close(fig)
    return targets


def _sheet(plt, marker, paper: str):
    """The page figure of one marker (:func:`write_marker_sheets`); ConfigError if it does not fit ``paper``."""
    img, cells = marker_image(marker)
    outer_mm = marker.size * 1000.0 * (cells + 2) / cells
    width_mm, height_mm = PAPER_MM.get(paper, (outer_mm + 40.0, outer_mm + 70.0))
    if outer_mm + 20.0 > width_mm or outer_mm + 50.0 > height_mm:
        raise ConfigError(
            f"marker {marker.id}: {outer_mm:.0f} mm with its quiet zone does not fit on {paper} "
            f"({width_mm:.0f} x {height_mm:.0f} mm); use --paper a3 or fit"
        )
    fig = plt.figure(figsize=(width_mm / 25.4, height_mm / 25.4))
    left = (width_mm - outer_mm) / 2.0
    bottom = height_mm - 15.0 - outer_mm
    ax = fig.add_axes([left / width_mm, bottom / height_mm, outer_mm / width_mm, outer_mm / height_mm])
    ax.imshow(img, cmap="gray", vmin=0, vmax=255, interpolation="nearest")
    ax.set_axis_off()
    fig.text(
        0.5,
        (bottom - 8.0) / height_mm,
        f"id {marker.id}   {marker.dictionary}   black square {marker.size * 1000:.0f} mm",
        ha="center",
        fontsize=12,
    )
    draw_scale_bar(fig, left, bottom - 30.0, width_mm, height_mm)
    return fig


def draw_scale_bar(fig, left_mm: float, bottom_mm: float, page_w_mm: float, page_h_mm: float) -> None:
    """A 100 mm bar in 10 mm steps on a page figure, its lower left corner at (left, bottom) [mm]."""
    bar = fig.add_axes([left_mm / page_w_mm, bottom_mm / page_h_mm, 100.0 / page_w_mm, 6.0 / page_h_mm])
    bar.set_xlim(0, 100)
    bar.set_ylim(0, 1)
    for k in range(10):
        bar.fill_between([10 * k, 10 * k + 10], 0, 1, color="black" if k % 2 == 0 else "white", lw=0)
    bar.set_yticks([])
    bar.set_xticks([0, 50, 100])
    bar.set_xticklabels(["0", "50", "100 mm (check with a ruler)"], fontsize=8)


def _detect(args) -> int:
    from tagloc.io.recordings import is_recording
    from tagloc.markers.camera import DEFAULT_CAMERA_IN_BASE, load_camera
    from tagloc.markers.database import load_marker_db
    from tagloc.markers.dictionaries import check_dictionary
    from tagloc.markers.files import detect_files
    from tagloc.markers.localize import MarkerLocalizerConfig

    recording = len(args.images) == 1 and is_recording(args.images[0])
    if args.camera is None and not recording:
        raise ConfigError("--camera is required for image files (a recording's camera_info can stand in)")
    camera = load_camera(args.camera) if args.camera else None
    db = load_marker_db(args.db) if args.db else None
    if args.dictionary:
        check_dictionary(args.dictionary)
    if not (args.size > 0 and math.isfinite(args.size)):
        raise ConfigError(f"--size {args.size}: must be > 0")
    camera_in_base = None
    if args.camera_in_base is not None:
        x, y, z, r, p, w = args.camera_in_base
        camera_in_base = (x, y, z, math.radians(r), math.radians(p), math.radians(w))
    config = MarkerLocalizerConfig(solver=args.solver)
    if recording:
        from tagloc.experiments.recordings import detect_recording

        results = detect_recording(
            args.images[0],
            camera,
            db,
            args.dictionary,
            args.size,
            camera_in_base,
            config,
            topics={"image": args.image_topic} if args.image_topic else None,
        )
    else:
        results = detect_files(
            args.images,
            camera,
            db,
            args.dictionary,
            args.size,
            DEFAULT_CAMERA_IN_BASE if camera_in_base is None else camera_in_base,
            config,
        )
    if args.json:
        json.dump(results, sys.stdout, indent=1)
        print()
    else:
        for entry in results:
            print(_describe(entry))
    failed = [e for e in results if "error" in e]
    for e in failed:
        print(f"tagloc: error: {e['error']}", file=sys.stderr)
    return 1 if failed else 0


def _describe(entry) -> str:
    lines = [f"{entry['image']}: {len(entry['markers'])} marker(s)"]
    for m in entry["markers"]:
        x, y, z = m["marker_in_camera"]["xyz"]
        status = "accepted" if m["accepted"] else f"rejected ({m['reason']})"
        lines.append(f"  id {m['id']:4d}  in camera x {x:+.3f} y {y:+.3f} z {z:+.3f} m  {status}")
    if entry["base_in_map"] is not None:
        bx, by, byaw = entry["base_in_map"]
        lines.append(f"  base_in_map x {bx:.3f} m  y {by:.3f} m  yaw {math.degrees(byaw):.2f} deg")
    return "\n".join(lines)


def _run_arguments(parser) -> None:
    parser.add_argument(
        "run", metavar="RUN",
        help="simulator run directory with camera frames, or a ROS 1/2 bag or MCAP with images (or, without "
        "images, FiducialTransformArray / AlvarMarkers detections)",
    )
    parser.add_argument(
        "--poses",
        default="truth",
        help="robot poses: truth (simulator), a TUM trajectory, a tagloc map output folder (its "
        "trajectory.tum), or none (chain markers seen together from the anchors) [truth]",
    )
    parser.add_argument("--camera", help="camera_info YAML or preset (default: the run's camera)")
    parser.add_argument(
        "--camera-in-base",
        type=float,
        nargs=6,
        metavar=("X", "Y", "Z", "ROLL", "PITCH", "YAW"),
        help="configured optical frame in base_link: metres and degrees (default 0 0 0.3 0 0 0)",
    )
    parser.add_argument("--db", help="marker database giving the marker sizes (default: every marker --size)")
    parser.add_argument("--size", type=float, default=0.20, help="marker side [m] without --db (default 0.2)")
    parser.add_argument("--no-tilt", action="store_true", help="keep the camera's roll and pitch as configured")
    parser.add_argument(
        "--max-accel", type=float, default=0.05, help="skip frames while the robot accelerates more [m/s²] (0.05)"
    )


def _degrees_pose(values) -> tuple:
    x, y, z, r, p, w = values
    return (x, y, z, math.radians(r), math.radians(p), math.radians(w))


def _run_survey(args, anchors=None, origin="poses"):
    from tagloc.experiments.survey import survey_run
    from tagloc.markers.camera import load_camera
    from tagloc.markers.database import load_marker_db
    from tagloc.markers.survey import SurveyConfig

    if not (args.size > 0 and math.isfinite(args.size)):
        raise ConfigError(f"--size {args.size}: must be > 0")
    if not args.max_accel > 0:
        raise ConfigError(f"--max-accel {args.max_accel}: must be > 0")
    return survey_run(
        args.run,
        poses=args.poses,
        camera_in_base=None if args.camera_in_base is None else _degrees_pose(args.camera_in_base),
        camera=load_camera(args.camera) if args.camera else None,
        sizes=load_marker_db(args.db) if args.db else args.size,
        anchors=anchors,
        origin=origin,
        config=SurveyConfig(calibrate_tilt=not args.no_tilt),
        max_accel=args.max_accel,
    )


def parse_anchor(text: str, size: float = 0.20):
    """``ID=X,Y,Z,ROLL,PITCH,YAW`` (metres, degrees) as a Marker."""
    from tagloc.markers.database import Marker

    try:
        key, values = text.split("=", 1)
        numbers = [float(v) for v in values.split(",")]
        if len(numbers) != 6:
            raise ValueError
        return Marker(int(key), *_degrees_pose(numbers), size=size)
    except ValueError:
        raise ConfigError(f"--anchor {text!r}: expected ID=X,Y,Z,ROLL,PITCH,YAW (metres, degrees)") from None


def _survey(args) -> int:
    from tagloc.experiments.survey import write_survey
    from tagloc.markers.database import load_marker_db

    out = Path(args.out)
    if out.suffix.lower() not in (".yaml", ".yml", ".txt"):
        raise ConfigError(f"--out {out}: expected a .yaml (marker database) or .txt (fiducial_slam map)")
    if out.exists() and not args.force:
        raise InputError(f"{out} exists (use --force to overwrite)")
    anchors = {m.id: m for m in load_marker_db(args.anchors)} if args.anchors else {}
    for text in args.anchor:
        m = parse_anchor(text, args.size)
        anchors[m.id] = m
    from tagloc.experiments.survey import graph_frame

    origin = args.origin or ("poses" if graph_frame(args.poses) else "first")
    result = _run_survey(args, anchors, origin)
    write_survey(result, out, map_txt=out.suffix.lower() == ".txt")
    r = result.result
    print(
        f"{args.run}: {r.sightings} sightings of {len(r.markers)} markers in {result.frames} frames, "
        f"RMS {r.rms_px:.3f} px"
    )
    if not args.no_tilt and args.poses != "none":
        print(_tilt_line(r))
    for s in r.markers:
        m = s.marker
        std = 1000.0 * math.sqrt(s.cov[0, 0] + s.cov[1, 1])
        tag = "  anchor" if s.anchor else ""
        print(
            f"  id {m.id:4d}  x {m.x:8.3f}  y {m.y:8.3f}  z {m.z:6.3f} m  yaw {math.degrees(m.yaw):7.2f} deg  "
            f"±{std:.1f} mm  {s.sightings} sightings{tag}"
        )
    for mid, n in sorted(r.left_out.items()):
        print(f"  id {mid:4d}  left out: {n} sighting(s)")
    print(f"wrote {out}")
    return 0


def _tilt_line(result) -> str:
    roll, pitch = (math.degrees(v) for v in result.camera_in_base[3:5])
    sr, sp = (math.degrees(math.sqrt(max(v, 0.0))) for v in (result.tilt_cov[0, 0], result.tilt_cov[1, 1]))
    return f"camera tilt: roll {roll:.3f} ± {sr:.3f} deg, pitch {pitch:.3f} ± {sp:.3f} deg"


def _check(args) -> int:
    from tagloc.experiments.survey import check_database
    from tagloc.markers.database import load_marker_db

    db = load_marker_db(args.database)
    args.db = args.db or args.database  # the checked database gives the marker sizes
    result = _run_survey(args)
    rows = check_database(db, result.result, args.sigma_xyz, math.radians(args.sigma_yaw))
    print(f"{args.database} against {args.run} ({result.result.sightings} sightings, poses {args.poses}):")
    if not args.no_tilt:
        print(_tilt_line(result.result))
    for row in rows:
        if row["offset"] is None:
            print(f"  id {row['id']:4d}  unseen")
            continue
        dx, dy, dz, _, _, dyaw = row["offset"]
        print(
            f"  id {row['id']:4d}  offset x {dx:+.3f} y {dy:+.3f} z {dz:+.3f} m  yaw {math.degrees(dyaw):+6.2f} deg"
            f"  d2 {row['d2']:8.1f}  {row['verdict']}"
        )
    bad = [r for r in rows if r["verdict"] != "ok"]
    listed = f"; not ok: {', '.join(str(r['id']) for r in bad)}" if bad else ""
    print(f"{len(rows) - len(bad)} of {len(rows)} ok{listed}")
    return 0 if not bad else 1
