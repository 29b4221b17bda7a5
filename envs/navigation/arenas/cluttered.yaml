# Training arena 3 (complex): boxes and pillars of mixed sizes with ~1.2 m passages.
name: cluttered
size: [12.0, 6.0]
obstacles:
  - {type: box, center: [-3.0, 0.0], half_size: [0.25, 0.8], yaw: 0.0}
  - {type: cylinder, center: [-1.8, 1.9], radius: 0.45}
  - {type: cylinder, center: [-1.8, -1.9], radius: 0.45}
  - {type: box, center: [-0.6, 0.9], half_size: [0.5, 0.25], yaw: 0.5}
  - {type: box, center: [-0.4, -1.1], half_size: [0.4, 0.3], yaw: -0.3}
  - {type: cylinder, center: [0.9, 0.0], radius: 0.35}
  - {type: box, center: [1.8, 1.8], half_size: [0.3, 0.6], yaw: 0.0}
  - {type: box, center: [1.9, -1.6], half_size: [0.3, 0.5], yaw: 0.2}
  - {type: cylinder, center: [3.1, 0.4], radius: 0.4}
start_region: [[-5.5, -2.5], [-4.0, 2.5]]
goal_region: [[4.0, -2.5], [5.5, 2.5]]
swap: true
