"""``tagloc markers generate|detect`` and ``tagloc bench markers`` (through a test parser)."""

import argparse
import json

import cv2
import numpy as np
import pytest

from tagloc.cli import main
from tagloc.cli.bench_markers import register_bench
from tagloc.markers.camera import save_camera_info
from tagloc.markers.database import load_marker_db
from tagloc.sim.camera import CeilingCamera, CeilingCameraConfig


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    d = tmp_path_factory.mktemp("scene")
    cam = CeilingCamera(CeilingCameraConfig(), load_marker_db("cedri"))
    cv2.imwrite(str(d / "one.png"), cam.render(np.array([3.1, 0.05, 0.3]), np.random.default_rng(0)))
    cv2.imwrite(str(d / "two.png"), cam.render(np.array([6.0, 0.7, 1.2]), np.random.default_rng(0)))
    cv2.imwrite(str(d / "big.png"), np.zeros((1080, 1920), np.uint8))
    (d / "junk.png").write_text("not an image")
    save_camera_info(cam.camera, d / "cam.yaml")
    return d


def test_detect_json(scene, capsys):
    imgs = [str(scene / n) for n in ("one.png", "two.png")]
    assert main(["markers", "detect", *imgs, "--camera", str(scene / "cam.yaml"), "--db", "cedri", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [e["image"] for e in out] == imgs
    one, two = out
    assert [m["id"] for m in one["markers"]] == [1]
    m = one["markers"][0]
    assert m["accepted"] and m["reason"] == "" and len(m["corners"]) == 4
    assert m["marker_in_camera"]["xyz"][2] == pytest.approx(2.2, abs=0.002)
    assert one["base_in_map"] == pytest.approx([3.1, 0.05, 0.3], abs=0.002)
    assert sorted(m["id"] for m in two["markers"]) == [2, 3]
    assert two["base_in_map"] == pytest.approx([6.0, 0.7, 1.2], abs=0.002)


def test_detect_without_database(scene, capsys):
    assert main(["markers", "detect", str(scene / "one.png"), "--camera", "d435i_480", "--json"]) == 0
    (entry,) = json.loads(capsys.readouterr().out)
    assert entry["base_in_map"] is None and entry["markers"][0]["reason"] == "no_database"
    assert entry["markers"][0]["marker_in_camera"]["xyz"][2] == pytest.approx(2.2, abs=0.002)


def test_detect_bad_input(scene, capsys):
    args = [str(scene / n) for n in ("one.png", "junk.png", "big.png")]
    assert main(["markers", "detect", *args, "--camera", str(scene / "cam.yaml"), "--json"]) == 1
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert "cannot read image" in out[1]["error"]
    assert "1920x1080 but camera" in out[2]["error"]
    assert captured.err.count("tagloc: error:") == 2
    assert main(["markers", "detect", args[0], "--camera", str(scene / "absent.yaml")]) == 1
    assert "absent.yaml: cannot read camera calibration" in capsys.readouterr().err
    assert main(["markers", "detect", args[0], "--camera", "d435i_480", "--dictionary", "DICT_9X9"]) == 1


def test_generate_true_size_png(tmp_path, capsys):
    out = tmp_path / "m.png"
    assert main(["markers", "generate", "--db", "cedri", "--out", str(out), "--dpi", "100"]) == 0
    files = sorted(tmp_path.glob("m_*.png"))
    assert len(files) == 20
    img = cv2.imread(str(files[7]), cv2.IMREAD_GRAYSCALE)
    detector = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11))
    corners, ids, _ = detector.detectMarkers(img)
    assert ids.ravel().tolist() == [7]
    side = np.linalg.norm(corners[0][0][0] - corners[0][0][1])
    assert side == pytest.approx(200 / 25.4 * 100, abs=1.5)  # 200 mm at 100 dpi
    assert main(["markers", "generate", "--db", "cedri", "--out", str(out)]) == 1  # no silent overwrite
    assert "exists" in capsys.readouterr().err


def test_generate_pdf_and_paper_check(tmp_path, capsys):
    assert main(["markers", "generate", "--db", "cedri", "--out", str(tmp_path / "m.pdf")]) == 0
    assert (tmp_path / "m.pdf").read_bytes()[:4] == b"%PDF"
    assert main(["markers", "generate", "--out", str(tmp_path / "a4.pdf"), "--paper", "a4"]) == 1
    assert "does not fit on a4" in capsys.readouterr().err


def test_bench_markers_json(tmp_path):
    parser = argparse.ArgumentParser()
    register_bench(parser.add_subparsers())
    out = tmp_path / "bench.json"
    args = parser.parse_args(["markers", "--json", str(out), "--frames", "2", "--cameras", "d435i_480"])
    assert args.func(args) == 0
    result = json.loads(out.read_text())
    keys = {"width", "height", "markers", "mode", "threads", "time_med_ms", "time_p95_ms"}
    assert all(keys <= set(row) for row in result["summary"])
    cases = {(r["markers"], r["mode"]) for r in result["summary"]}
    assert cases == {(n, m) for n in (0, 1, 3) for m in ("full", "predicted")}
    assert {r["threads"] for r in result["summary"]} >= {1}
    planar = [a for a in result["accuracy"] if a["solver"] == "planar" and a["markers"] == 1]
    assert planar and planar[0]["pos_max_mm"] < 5.0


def test_pdf_sheets_are_written_atomically(tmp_path):
    """A marker that does not fit the paper, on the third page, leaves the old PDF whole and no temporary file."""
    import dataclasses
    import re

    from tagloc.cli.markers import write_marker_sheets
    from tagloc.errors import ConfigError
    from tagloc.markers.database import MarkerDatabase

    db = load_marker_db("cedri")
    out = tmp_path / "sheets.pdf"
    write_marker_sheets(db, out, "a3", 100, force=False)
    old = out.read_bytes()
    assert old[:5] == b"%PDF-" and len(re.findall(rb"/Type\s*/Page\b", old)) == len(db) == 20
    markers = list(db)
    markers[2] = dataclasses.replace(markers[2], size=0.3)  # 375 mm with its quiet zone: not on a3
    with pytest.raises(ConfigError, match=f"marker {markers[2].id}: 375 mm"):
        write_marker_sheets(MarkerDatabase(markers, source="test"), out, "a3", 100, force=True)
    assert out.read_bytes() == old
    assert [p.name for p in tmp_path.iterdir()] == ["sheets.pdf"]
    with pytest.raises(ConfigError):
        write_marker_sheets(MarkerDatabase(markers, source="test"), tmp_path / "new.pdf", "a3", 100, force=False)
    assert not (tmp_path / "new.pdf").exists()
