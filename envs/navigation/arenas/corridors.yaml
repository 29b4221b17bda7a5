# Unseen arena: three corridors separated by long walls, with obstacles inside.
name: corridors
size: [12.0, 6.0]
obstacles:
  - {type: box, center: [0.0, 1.0], half_size: [3.0, 0.1], yaw: 0.0}
  - {type: box, center: [0.0, -1.0], half_size: [3.0, 0.1], yaw: 0.0}
  - {type: box, center: [-1.5, 2.2], half_size: [0.25, 0.25], yaw: 0.0}
  - {type: box, center: [1.0, -2.3], half_size: [0.3, 0.2], yaw: 0.0}
  - {type: cylinder, center: [1.5, 0.0], radius: 0.2}
start_region: [[-5.5, -2.5], [-4.0, 2.5]]
goal_region: [[4.0, -2.5], [5.5, 2.5]]
swap: true
