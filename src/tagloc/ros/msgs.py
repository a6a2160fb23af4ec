"""Message classes that Debian lacks, built at run time with genpy from their ``.msg`` definitions.

Debian 12 packages neither ``fiducial_msgs`` (Ubiquity's aruco_detect) nor
``ar_track_alvar_msgs``, and ``scripts/setup.sh`` does not install ``diagnostic_msgs`` (amcl's
``/diagnostics``). rosbag builds classes for unknown types from the definition text a bag
carries (``genpy.dynamic.generate_dynamic``); we do the same from the definitions below (fields as
in UbiquityRobotics/fiducials ``fiducial_msgs/msg``, ros-perception/ar_track_alvar
``ar_track_alvar_msgs/msg`` and ros/common_msgs ``diagnostic_msgs/msg``). genpy derives the MD5
sums from the field lists, so the classes interoperate with nodes built from the real packages.
"""

from __future__ import annotations

import functools

import genpy.dynamic
from geometry_msgs.msg import PoseStamped, Transform

_SEP = "=" * 80

_DEFINITIONS = {
    "fiducial_msgs/Fiducial": "int32 fiducial_id\nint32 direction\n"
    + "".join(f"float64 x{i}\nfloat64 y{i}\n" for i in range(4)),
    "fiducial_msgs/FiducialArray": "Header header\nint32 image_seq\nfiducial_msgs/Fiducial[] fiducials\n",
    "fiducial_msgs/FiducialTransform": "int32 fiducial_id\ngeometry_msgs/Transform transform\nfloat64 image_error\n"
    "float64 object_error\nfloat64 fiducial_area\nbool detected\n",
    "fiducial_msgs/FiducialTransformArray": "Header header\nint32 image_seq\nFiducialTransform[] transforms\n",
    "ar_track_alvar_msgs/AlvarMarker": "Header header\nuint32 id\nuint32 confidence\n"
    "geometry_msgs/PoseStamped pose\n",
    "ar_track_alvar_msgs/AlvarMarkers": "Header header\nAlvarMarker[] markers\n",
    "diagnostic_msgs/KeyValue": "string key\nstring value\n",
    "diagnostic_msgs/DiagnosticStatus": "byte OK=0\nbyte WARN=1\nbyte ERROR=2\nbyte STALE=3\nbyte level\n"
    "string name\nstring message\nstring hardware_id\nKeyValue[] values\n",
    "diagnostic_msgs/DiagnosticArray": "Header header\nDiagnosticStatus[] status\n",
}

# The installed message types each definition refers to; genpy needs their text too.
_INSTALLED = {"geometry_msgs/Transform": Transform, "geometry_msgs/PoseStamped": PoseStamped}


def _full_text(name: str) -> str:
    """The definition of ``name`` followed by every type it uses, as a bag's connection header carries it."""
    parts = [_DEFINITIONS[name]]
    pkg = name.split("/")[0]
    for other, text in _DEFINITIONS.items():
        if other != name and other.startswith(pkg + "/"):
            parts.append(f"{_SEP}\nMSG: {other}\n{text}")
    for other, cls in _INSTALLED.items():
        parts.append(f"{_SEP}\nMSG: {other}\n{cls._full_text}")
    parts.append(f"{_SEP}\nMSG: std_msgs/Header\nuint32 seq\ntime stamp\nstring frame_id\n")
    return "\n".join(parts)


@functools.cache
def message_class(name: str) -> type:
    """The genpy class of ``name``, one of :data:`MESSAGE_TYPES`."""
    if name not in _DEFINITIONS:
        raise KeyError(f"no definition for {name} (known: {', '.join(_DEFINITIONS)})")
    return genpy.dynamic.generate_dynamic(name, _full_text(name))[name]


MESSAGE_TYPES = tuple(_DEFINITIONS)
