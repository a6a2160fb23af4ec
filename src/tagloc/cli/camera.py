"""``tagloc camera board|calibrate``: print a ChArUco board, and fit a camera's intrinsics to views of it."""

from __future__ import annotations

from pathlib import Path

from tagloc.errors import ConfigError, InputError

_IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm")


def register(subparsers) -> None:
    parser = subparsers.add_parser("camera", help="print a ChArUco board; calibrate the camera's intrinsics")
    sub = parser.add_subparsers(dest="camera_command", metavar="ACTION", required=True)

    board = sub.add_parser("board", help="draw the ChArUco calibration board at true size (PDF or PNG)")
    board.add_argument("--out", required=True, help="output .pdf (one page) or .png")
    board.add_argument("--board", help="board YAML (squares_x, squares_y, square_length, marker_length, dictionary)")
    board.add_argument("--dpi", type=int, default=300, help="PNG resolution [dots per inch] (default 300)")
    board.add_argument("--force", action="store_true", help="overwrite --out")
    board.set_defaults(func=_board)

    cal = sub.add_parser("calibrate", help="fit K and the distortion to views of the board; write camera_info YAML")
    cal.add_argument(
        "inputs", nargs="+", metavar="IMAGES|RUN",
        help="image files or directories of them, a simulator run directory, or a ROS bag / MCAP with images",
    )
    cal.add_argument("--out", required=True, help="camera_info YAML to write")
    cal.add_argument("--board", help="board YAML as for 'camera board' (default: the default board)")
    cal.add_argument(
        "--distortion-model", choices=["plumb_bob", "rational_polynomial"], default="plumb_bob",
        help="distortion model (default plumb_bob: k1 k2 p1 p2 k3)",
    )
    cal.add_argument("--name", default="camera", help="camera_name written (default camera)")
    cal.add_argument("--every", type=int, default=1, help="use every N-th frame of a run or recording (default 1)")
    cal.add_argument("--image-topic", help="recording: the image topic (default: found by type)")
    cal.add_argument("--force", action="store_true", help="overwrite --out")
    cal.set_defaults(func=_calibrate)


def _board(args) -> int:
    import cv2

    from tagloc.atomic import atomic_path
    from tagloc.cli.markers import draw_scale_bar
    from tagloc.markers.calibration import board_image, load_board

    board = load_board(args.board)
    out = Path(args.out)
    if out.suffix.lower() not in (".pdf", ".png"):
        raise ConfigError(f"--out {out}: expected a .pdf or .png file name")
    if out.exists() and not args.force:
        raise InputError(f"{out} exists (use --force to overwrite)")
    if not 50 <= args.dpi <= 2400:
        raise ConfigError(f"--dpi {args.dpi}: must be within 50-2400")
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    img = board_image(board, 200)
    width_mm, height_mm = (1000.0 * v for v in board.size)
    page_w, page_h = max(297.0, width_mm + 40.0), max(210.0, height_mm + 50.0)  # A4 landscape, or larger
    left, bottom = (page_w - width_mm) / 2.0, page_h - 12.0 - height_mm
    fig = plt.figure(figsize=(page_w / 25.4, page_h / 25.4))
    ax = fig.add_axes([left / page_w, bottom / page_h, width_mm / page_w, height_mm / page_h])
    ax.imshow(cv2.cvtColor(img, cv2.COLOR_GRAY2RGB), interpolation="nearest")
    ax.set_axis_off()
    fig.text(
        0.5, (bottom - 10.0) / page_h,
        f"ChArUco {board.squares_x} x {board.squares_y}, squares {1000 * board.square_length:.1f} mm, "
        f"markers {1000 * board.marker_length:.1f} mm, {board.dictionary}  (print at 100 %)",
        ha="center", fontsize=9,
    )
    draw_scale_bar(fig, left, bottom - 30.0, page_w, page_h)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=args.dpi, format=out.suffix.lower()[1:])
    plt.close(fig)
    print(f"wrote {out}: {width_mm:.0f} x {height_mm:.0f} mm board on a {page_w:.0f} x {page_h:.0f} mm page")
    return 0


def _views(inputs, every: int, image_topic):
    """``(source, grey image)`` of every input: image files, directories, a run directory or a recording."""
    import cv2

    from tagloc.io.recordings import Recording, is_recording
    from tagloc.markers.files import read_gray

    if every < 1:
        raise ConfigError(f"--every {every}: must be at least 1")
    for item in inputs:
        path = Path(item)
        if is_recording(path):
            with Recording(path, {"image": image_topic} if image_topic else None) as rec:
                rec.require("image")
                for k, e in enumerate(rec.events(["image"])):
                    if k % every == 0:
                        img = e.image
                        yield f"{path}#{e.stamp:.6f}", cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
        elif (path / "meta.json").is_file():
            from tagloc.sim.log import load_run

            run = load_run(path)
            if run.camera is None:
                raise InputError(f"{path}: the run has no camera frames (simulate it with --camera)")
            for k in range(0, len(run.camera["stamp"]), every):
                yield f"{path} frame {k}", run.camera_frame(k)
        elif path.is_dir():
            files = sorted(p for p in path.iterdir() if p.suffix.lower() in _IMAGE_SUFFIXES)
            if not files:
                raise InputError(f"{path}: no image files ({', '.join(_IMAGE_SUFFIXES)})")
            for p in files:
                yield str(p), read_gray(p)
        else:
            yield str(path), read_gray(path)


def _calibrate(args) -> int:
    from tagloc.markers.calibration import calibrate_camera, load_board
    from tagloc.markers.camera import save_camera_info

    board = load_board(args.board)
    out = Path(args.out)
    if out.exists() and not args.force:
        raise InputError(f"{out} exists (use --force to overwrite)")
    cal = calibrate_camera(_views(args.inputs, args.every, args.image_topic), board, args.distortion_model, args.name)
    save_camera_info(cal.camera, out)
    c, s = cal.camera, cal.std
    print(f"{len(cal.views)} view(s), {cal.corners} corners, {len(cal.skipped)} skipped; "
          f"reprojection RMS {cal.rms_px:.3f} px")
    for key in ("fx", "fy", "cx", "cy"):
        print(f"  {key} {getattr(c, key):9.3f} px  (std {s[key]:.3f})")
    names = [k for k in s if k not in ("fx", "fy", "cx", "cy")]
    print("  dist " + "  ".join(f"{k} {v:+.5f}" for k, v in zip(names, c.dist, strict=True)))
    print(f"wrote {out}")
    return 0
