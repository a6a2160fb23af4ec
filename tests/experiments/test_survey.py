"""Checking a marker database against a survey (``tagloc markers check``)."""

from __future__ import annotations

import dataclasses
import math

import pytest

from tagloc.experiments.survey import check_database
from tagloc.markers.database import MarkerDatabase, load_marker_db
from tests.markers.test_survey import _markers, _survey


def test_check_flags_the_moved_and_the_turned_marker_only():
    """The issue's test: one marker moved 0.3 m, one rotated 10°: each is flagged, no other."""
    db = _markers()
    result = _survey(db, (0.0, 1.0), origin="poses")
    wrong = MarkerDatabase(
        [
            dataclasses.replace(m, x=m.x + 0.3)
            if m.id == 3
            else dataclasses.replace(m, yaw=m.yaw + math.radians(10.0))
            if m.id == 5
            else m
            for m in db
        ]
        + [load_marker_db("cedri")[19]],
        "hand survey",
    )
    rows = {r["id"]: r for r in check_database(wrong, result)}
    assert rows[3]["verdict"] == "wrong" and rows[3]["offset"][0] == pytest.approx(0.3, abs=0.003)
    assert rows[5]["verdict"] == "wrong" and math.degrees(rows[5]["offset"][5]) == pytest.approx(10.0, abs=0.05)
    assert rows[19]["verdict"] == "unseen"
    assert all(rows[i]["verdict"] == "ok" for i in (0, 1, 2))
    # With a hand survey good to 2 cm per axis: 3 cm is ok (d² 2.25), 8 cm suspect (16), 12 cm wrong (36).
    for dy, verdict in ((0.03, "ok"), (0.08, "suspect"), (0.12, "wrong")):
        moved = MarkerDatabase([dataclasses.replace(m, y=m.y + dy) if m.id == 1 else m for m in db], "t")
        assert {r["id"]: r["verdict"] for r in check_database(moved, result)}[1] == verdict
