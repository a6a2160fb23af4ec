"""Marker database: the builtin CeDRI table, YAML round trip, validation errors."""

import numpy as np
import pytest

from tagloc.errors import FormatError, InputError
from tagloc.markers.database import Marker, MarkerDatabase, load_marker_db, save_marker_db

TABLE_4_1 = {
    0: (0, 0),
    1: (3, 0),
    2: (6, 1.5),
    3: (6, 0),
    4: (6, -1.5),
    5: (8.5, 0),
    6: (10.5, 1.5),
    7: (10.5, 0),
    8: (10.5, -1.5),
    9: (13.5, 0),
    10: (16.5, 0),
    11: (18.3, 0),
    12: (19.5, -1.5),
    13: (19.5, -2.5),
    14: (19.5, -6),
    15: (19.5, -8.5),
    16: (19.5, -11.5),
    17: (19.5, -14.9),
    18: (21.3, 0),
    19: (23.8, 0),
}


def test_cedri_is_table_4_1():
    db = load_marker_db("cedri")
    assert len(db) == 20
    for marker_id, (x, y) in TABLE_4_1.items():
        m = db[marker_id]
        assert (m.x, m.y, m.z, m.size, m.yaw) == (x, y, 2.5, 0.20, 0.0)
        assert m.dictionary == "DICT_APRILTAG_36h11"


def test_face_down_convention():
    m = Marker(1, 1.0, 2.0, 2.5, size=0.2)
    t = m.marker_in_map()
    assert np.allclose(t[:3, 2], [0, 0, -1])  # face looks down
    assert np.allclose(t[:3, 0], [1, 0, 0])  # printed right edge along map +x
    corners = m.corners_in_map()
    assert np.allclose(corners[0], [0.9, 1.9, 2.5])  # printed top-left: marker (-h, +h), marker y = map -y
    assert np.allclose(corners.mean(axis=0), [1.0, 2.0, 2.5])
    turned = Marker(1, 0.0, 0.0, 2.5, yaw=np.pi / 2).marker_in_map()
    assert np.allclose(turned[:3, 0], [0, 1, 0])


def test_round_trip(tmp_path):
    db = MarkerDatabase([Marker(5, 1.0, -2.0, 2.4, 0.01, -0.02, 0.3, 0.15, "DICT_5X5_1000")])
    save_marker_db(db, tmp_path / "db.yaml")
    back = load_marker_db(tmp_path / "db.yaml")
    assert back[5] == db[5]


@pytest.mark.parametrize(
    "text, message",
    [
        ("markers:\n - {id: 1, x: 0, y: 0, z: 2.5}\n - {id: 1, x: 1, y: 0, z: 2.5}\n", "id 1 appears twice"),
        ("markers:\n - {id: 1, x: 0, y: 0, z: 2.5, dictionary: DICT_9X9}\n", "unknown marker dictionary"),
        ("markers:\n - {id: 1, x: 0, y: 0, z: 2.5, size: 0}\n", "size=0"),
        ("markers:\n - {id: 1, x: 0, y: 0, z: 2.5, size: -0.1}\n", "size=-0.1"),
        ("markers:\n - {id: 1, x: 0, y: 0}\n", "missing z"),
        ("markers:\n - {id: 1, x: 0, y: 0, z: 2.5, colour: red}\n", "unknown key"),
        ("markers:\n - {id: 60, x: 0, y: 0, z: 2.5, dictionary: DICT_4X4_50}\n", "beyond DICT_4X4_50"),
        ("markers: [1, 2", "not valid YAML"),
    ],
)
def test_validation(tmp_path, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(FormatError, match=message) as info:
        load_marker_db(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_unseen_id_lookup():
    db = load_marker_db("cedri")
    assert 42 not in db and db.get(42) is None
    with pytest.raises(InputError, match="no marker with id 42"):
        db[42]


def test_survey_covariance_is_read_and_checked(tmp_path):
    """A database written with a survey section carries each marker's 6×6 covariance; one without has none."""
    db = MarkerDatabase([Marker(0, 0.0, 0.0, 2.5), Marker(4, 3.0, 1.0, 2.5)])
    cov = np.diag([1e-4, 4e-4, 1e-6, 1e-5, 1e-5, 9e-6])
    path = tmp_path / "surveyed.yaml"
    save_marker_db(db, path, survey={"markers": {4: {"sightings": 9, "cov": cov.tolist()}, 0: {"anchor": True}}})
    loaded = load_marker_db(path)
    assert loaded.has_pose_covariances and loaded.pose_cov(0) is None
    assert np.array_equal(loaded.pose_cov(4), cov)
    plain = tmp_path / "plain.yaml"
    save_marker_db(db, plain)
    assert not load_marker_db(plain).has_pose_covariances and load_marker_db(plain).pose_cov(4) is None
    for bad, message in ((np.eye(3).tolist(), "symmetric 6x6"), ((-np.eye(6)).tolist(), "positive semi-definite"),
                         ([[1, 2], [3]], "6x6 matrix of numbers")):
        save_marker_db(db, path, survey={"markers": {4: {"cov": bad}}})
        with pytest.raises(FormatError, match=message):
            load_marker_db(path)
    save_marker_db(db, path, survey={"markers": {7: {"cov": cov.tolist()}}})
    with pytest.raises(FormatError, match="marker 7, which is not in the database"):
        load_marker_db(path)
