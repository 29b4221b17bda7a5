# Training arena 3 (complex): boxes and pillars of mixed sizes with 1.2-1.6 m passages.
name: cluttered
size: [12.0, 6.0]
obstacles:
  - {type: box, center: [-3.0, 0.0], half_size: [0.25, 0.7], yaw: 0.0}
  - {type: cylinder, center: [-1.8, 2.0], radius: 0.4}
  - {type: cylinder, center: [-1.8, -2.0], radius: 0.4}
  - {type: box, center: [-0.5, 1.0], half_size: [0.45, 0.2], yaw: 0.5}
  - {type: box, center: [-0.5, -1.2], half_size: [0.35, 0.25], yaw: -0.3}
  - {type: cylinder, center: [1.2, 0.0], radius: 0.3}
  - {type: box, center: [2.3, 2.0], half_size: [0.25, 0.5], yaw: 0.0}
  - {type: box, center: [2.3, -1.9], half_size: [0.25, 0.5], yaw: 0.2}
start_region: [[-5.5, -2.5], [-4.0, 2.5]]
goal_region: [[4.0, -2.5], [5.5, 2.5]]
swap: true
