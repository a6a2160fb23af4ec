"""Names of the marker dictionaries (OpenCV ``cv2.aruco``) and cached access to them."""

from __future__ import annotations

from functools import lru_cache

import cv2

from tagloc.errors import ConfigError

#: Dictionary names accepted in databases and configs, as spelled in OpenCV (``DICT_...``).
DICTIONARY_NAMES = (
    "DICT_APRILTAG_36h11",
    "DICT_APRILTAG_36h10",
    "DICT_APRILTAG_25h9",
    "DICT_APRILTAG_16h5",
    "DICT_ARUCO_ORIGINAL",
    "DICT_ARUCO_MIP_36h12",
    "DICT_4X4_50",
    "DICT_4X4_100",
    "DICT_4X4_250",
    "DICT_4X4_1000",
    "DICT_5X5_50",
    "DICT_5X5_100",
    "DICT_5X5_250",
    "DICT_5X5_1000",
    "DICT_6X6_50",
    "DICT_6X6_100",
    "DICT_6X6_250",
    "DICT_6X6_1000",
    "DICT_7X7_50",
    "DICT_7X7_100",
    "DICT_7X7_250",
    "DICT_7X7_1000",
)

DEFAULT_DICTIONARY = "DICT_APRILTAG_36h11"


def check_dictionary(name: str) -> str:
    """Return ``name`` if it is a known dictionary, else raise ConfigError listing a few valid ones."""
    if name not in DICTIONARY_NAMES:
        raise ConfigError(f"unknown marker dictionary {name!r} (valid: {', '.join(DICTIONARY_NAMES[:6])}, ...)")
    return name


@lru_cache(maxsize=None)
def get_dictionary(name: str) -> cv2.aruco.Dictionary:
    """The OpenCV dictionary called ``name`` (e.g. ``DICT_APRILTAG_36h11``)."""
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, check_dictionary(name)))


def dictionary_length(name: str) -> int:
    """Number of marker ids in the dictionary."""
    return int(get_dictionary(name).bytesList.shape[0])


def marker_cells(name: str) -> int:
    """Side of the black square in cells: data bits plus a one-cell black border on each side."""
    return int(get_dictionary(name).markerSize) + 2
