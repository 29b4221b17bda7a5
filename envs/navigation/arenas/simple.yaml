# Training arena 1: a few isolated obstacles between the end regions.
name: simple
size: [12.0, 6.0]
obstacles:
  - {type: box, center: [0.0, 0.0], half_size: [0.3, 1.0], yaw: 0.0}
  - {type: cylinder, center: [-2.5, 1.5], radius: 0.4}
  - {type: cylinder, center: [2.5, -1.5], radius: 0.4}
start_region: [[-5.5, -2.5], [-4.0, 2.5]]
goal_region: [[4.0, -2.5], [5.5, 2.5]]
swap: true
