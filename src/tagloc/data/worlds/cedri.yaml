# The CeDRI hallways (IPB), rebuilt from the dissertation's chapter 4 (Figure 4.8, Table 4.1).
# Format: docs/sim.md. Frame: map = marker 0 at the origin, x along the main hallway. Units: m.
name: cedri
ceiling_height: 2.5
# The walkable floor: main hallway (y in [-1.25, 1.25]) with four lab-door alcoves at x = 6 and 10.5,
# the east lobby (Eco Buggy), the side hallway x in [18.5, 20.5] toward -y and the computer labs' lobby.
outline:
  - [-1.5, -1.25]
  - [5.2, -1.25]
  - [5.2, -2.1]
  - [6.8, -2.1]
  - [6.8, -1.25]
  - [9.7, -1.25]
  - [9.7, -2.1]
  - [11.3, -2.1]
  - [11.3, -1.25]
  - [18.5, -1.25]
  - [18.5, -15.8]
  - [16.5, -15.8]
  - [16.5, -17.8]
  - [22.5, -17.8]
  - [22.5, -15.8]
  - [20.5, -15.8]
  - [20.5, -1.25]
  - [25.0, -1.25]
  - [25.0, 3.5]
  - [20.5, 3.5]
  - [20.5, 1.25]
  - [11.3, 1.25]
  - [11.3, 2.1]
  - [9.7, 2.1]
  - [9.7, 1.25]
  - [6.8, 1.25]
  - [6.8, 2.1]
  - [5.2, 2.1]
  - [5.2, 1.25]
  - [-1.5, 1.25]
# Inner walls: the jambs of the narrow door into the side hallway (gap x in [19.15, 20.15], near (19.75, 0)).
walls:
  - name: narrow_door_west_jamb
    points: [[18.5, -1.25], [19.15, -1.25]]
  - name: narrow_door_east_jamb
    points: [[20.15, -1.25], [20.5, -1.25]]
# Doors on the outline's walls. Glass panes sit at LiDAR height; beams pass them only when the LiDAR's
# see_through_glass option is on (the real robot's paper strips turn it off). Maps always draw doors as walls.
doors:
  - {name: entrance, points: [[-1.5, -0.9], [-1.5, 0.9]], glass: true}
  - {name: exit, points: [[25.0, -0.6], [25.0, 1.2]], glass: true}
  - {name: robotics_lab_1, points: [[5.4, 2.1], [6.6, 2.1]], glass: true}
  - {name: robotics_lab_2, points: [[5.4, -2.1], [6.6, -2.1]], glass: true}
  - {name: robotics_lab_3, points: [[9.9, 2.1], [11.1, 2.1]], glass: true}
  - {name: robotics_lab_4, points: [[9.9, -2.1], [11.1, -2.1]], glass: true}
  - {name: office_1, points: [[1.6, 1.25], [2.6, 1.25]], glass: false}
  - {name: office_2, points: [[14.6, -1.25], [15.6, -1.25]], glass: false}
  - {name: computer_lab_1, points: [[18.5, -7.6], [18.5, -6.6]], glass: true}
  - {name: computer_lab_2, points: [[20.5, -10.6], [20.5, -9.6]], glass: true}
  - {name: computer_lab_3, points: [[17.2, -17.8], [18.4, -17.8]], glass: true}
  - {name: computer_lab_4, points: [[20.6, -17.8], [21.8, -17.8]], glass: true}
# Rooms behind glass doors: LiDAR sees their walls through the glass; the map never has them.
rooms:
  - name: robotics_labs_north
    points: [[3.5, 1.25], [3.5, 6.0], [12.5, 6.0], [12.5, 1.25]]
  - name: robotics_labs_south
    points: [[3.5, -1.25], [3.5, -6.0], [12.5, -6.0], [12.5, -1.25]]
  - name: computer_labs_west
    points: [[18.5, -4.0], [14.5, -4.0], [14.5, -15.8]]
  - name: computer_labs_east
    points: [[20.5, -4.0], [24.5, -4.0], [24.5, -15.8]]
  - name: computer_labs_south
    points: [[16.5, -17.8], [16.5, -21.0], [22.5, -21.0], [22.5, -17.8]]
# Landmarks: the students' cabinets (red blocks) and the IPB Eco Buggy (green).
obstacles:
  - name: cabinets_1
    kind: cabinet
    polygon: [[12.2, 0.8], [15.4, 0.8], [15.4, 1.25], [12.2, 1.25]]
  - name: cabinets_2
    kind: cabinet
    polygon: [[-0.6, -1.25], [1.2, -1.25], [1.2, -0.8], [-0.6, -0.8]]
  - name: cabinets_3
    kind: cabinet
    polygon: [[20.05, -13.6], [20.5, -13.6], [20.5, -12.1], [20.05, -12.1]]
  - name: eco_buggy
    kind: vehicle
    polygon: [[21.8, 2.0], [24.2, 2.0], [24.2, 3.2], [21.8, 3.2]]
# Table 4.1: 20 tags, 0.20 m, on the 2.5 m ceiling. Yaw 0: every marker's x axis along the map's x
# (the dissertation does not give the yaw).
markers:
  dictionary: DICT_APRILTAG_36h11
  size: 0.2
  z: 2.5
  yaw: 0.0
  items:
    - {id: 0, x: 0.0, y: 0.0}
    - {id: 1, x: 3.0, y: 0.0}
    - {id: 2, x: 6.0, y: 1.5}
    - {id: 3, x: 6.0, y: 0.0}
    - {id: 4, x: 6.0, y: -1.5}
    - {id: 5, x: 8.5, y: 0.0}
    - {id: 6, x: 10.5, y: 1.5}
    - {id: 7, x: 10.5, y: 0.0}
    - {id: 8, x: 10.5, y: -1.5}
    - {id: 9, x: 13.5, y: 0.0}
    - {id: 10, x: 16.5, y: 0.0}
    - {id: 11, x: 18.3, y: 0.0}
    - {id: 12, x: 19.5, y: -1.5}
    - {id: 13, x: 19.5, y: -2.5}
    - {id: 14, x: 19.5, y: -6.0}
    - {id: 15, x: 19.5, y: -8.5}
    - {id: 16, x: 19.5, y: -11.5}
    - {id: 17, x: 19.5, y: -14.9}
    - {id: 18, x: 21.3, y: 0.0}
    - {id: 19, x: 23.8, y: 0.0}
waypoints: cedri_waypoints.yaml
