# CeDRI hallway ceiling markers: the dissertation's Table 4.1 (20 markers, 20 x 20 cm, ceiling at 2.5 m).
# Marker 0 is the map origin. The dissertation used ar_track_alvar tags and gives no marker
# orientation; here every marker is an AprilTag 36h11 (OpenCV DICT_APRILTAG_36h11) with yaw 0:
# face down, printed right edge along map +x, printed top along map -y (see docs/markers.md).
dictionary: DICT_APRILTAG_36h11
size: 0.20
markers:
  - {id: 0, x: 0.0, y: 0.0, z: 2.5}
  - {id: 1, x: 3.0, y: 0.0, z: 2.5}
  - {id: 2, x: 6.0, y: 1.5, z: 2.5}
  - {id: 3, x: 6.0, y: 0.0, z: 2.5}
  - {id: 4, x: 6.0, y: -1.5, z: 2.5}
  - {id: 5, x: 8.5, y: 0.0, z: 2.5}
  - {id: 6, x: 10.5, y: 1.5, z: 2.5}
  - {id: 7, x: 10.5, y: 0.0, z: 2.5}
  - {id: 8, x: 10.5, y: -1.5, z: 2.5}
  - {id: 9, x: 13.5, y: 0.0, z: 2.5}
  - {id: 10, x: 16.5, y: 0.0, z: 2.5}
  - {id: 11, x: 18.3, y: 0.0, z: 2.5}
  - {id: 12, x: 19.5, y: -1.5, z: 2.5}
  - {id: 13, x: 19.5, y: -2.5, z: 2.5}
  - {id: 14, x: 19.5, y: -6.0, z: 2.5}
  - {id: 15, x: 19.5, y: -8.5, z: 2.5}
  - {id: 16, x: 19.5, y: -11.5, z: 2.5}
  - {id: 17, x: 19.5, y: -14.9, z: 2.5}
  - {id: 18, x: 21.3, y: 0.0, z: 2.5}
  - {id: 19, x: 23.8, y: 0.0, z: 2.5}
