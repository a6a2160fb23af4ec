# Waypoint graph of the CeDRI hallways (the dissertation's /robot_cedri database). Format: docs/sim.md.
# Node k < 20 sits under marker k (Table 4.1). Edges are undirected; cost defaults to their length [m].
nodes:
  - {id: 0, name: entrance, pose: [0.0, 0.0, 0.0]}
  - {id: 1, name: main_hall_1, pose: [3.0, 0.0, 0.0]}
  - {id: 2, name: robotics_lab_1, pose: [6.0, 1.5, 1.5708]}
  - {id: 3, name: main_hall_2, pose: [6.0, 0.0, 0.0]}
  - {id: 4, name: robotics_lab_2, pose: [6.0, -1.5, -1.5708]}
  - {id: 5, name: main_hall_3, pose: [8.5, 0.0, 0.0]}
  - {id: 6, name: robotics_lab_3, pose: [10.5, 1.5, 1.5708]}
  - {id: 7, name: main_hall_4, pose: [10.5, 0.0, 0.0]}
  - {id: 8, name: robotics_lab_4, pose: [10.5, -1.5, -1.5708]}
  - {id: 9, name: main_hall_5, pose: [13.5, 0.0, 0.0]}
  - {id: 10, name: main_hall_6, pose: [16.5, 0.0, 0.0]}
  - {id: 11, name: main_hall_7, pose: [18.3, 0.0, 0.0]}
  - {id: 12, name: narrow_door, pose: [19.5, -1.5, -1.5708]}
  - {id: 13, name: side_hall_1, pose: [19.5, -2.5, -1.5708]}
  - {id: 14, name: side_hall_2, pose: [19.5, -6.0, -1.5708]}
  - {id: 15, name: side_hall_3, pose: [19.5, -8.5, -1.5708]}
  - {id: 16, name: side_hall_4, pose: [19.5, -11.5, -1.5708]}
  - {id: 17, name: side_hall_5, pose: [19.5, -14.9, -1.5708]}
  - {id: 18, name: main_hall_8, pose: [21.3, 0.0, 0.0]}
  - {id: 19, name: exit, pose: [23.8, 0.0, 0.0]}
  - {id: 20, name: junction, pose: [19.75, 0.0, -1.5708]}
  - {id: 21, name: computer_labs, pose: [19.5, -16.8, -1.5708]}
edges:
  - [0, 1]
  - [1, 3]
  - [3, 2]
  - [3, 4]
  - [3, 5]
  - [5, 7]
  - [7, 6]
  - [7, 8]
  - [7, 9]
  - [9, 10]
  - [10, 11]
  - [11, 20]
  - [20, 18]
  - [18, 19]
  - [20, 12]
  - [12, 13]
  - [13, 14]
  - [14, 15]
  - [15, 16]
  - [16, 17]
  - [17, 21]
# The three routes of the dissertation's Figure 6.2 as start/goal nodes (our reading; only route 2 is
# described in its text: through the narrow door near (19.75, 0) and past markers 12 and 13).
routes:
  "1": {start: 0, goal: 6}
  "2": {start: 2, goal: 17}
  "3": {start: 19, goal: 4}
