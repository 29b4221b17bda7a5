# Training arena 2: boxes moved uniformly within their jitter at every reset.
name: random_boxes
size: [12.0, 6.0]
obstacles:
  - {type: box, center: [-2.8, 1.3], half_size: [0.3, 0.4], yaw: 0.0, jitter: [0.5, 0.6]}
  - {type: box, center: [-2.8, -1.3], half_size: [0.4, 0.3], yaw: 0.0, jitter: [0.5, 0.6]}
  - {type: box, center: [-0.8, 0.0], half_size: [0.35, 0.35], yaw: 0.4, jitter: [0.5, 0.8]}
  - {type: box, center: [1.2, 1.5], half_size: [0.3, 0.5], yaw: 0.0, jitter: [0.5, 0.5]}
  - {type: box, center: [1.2, -1.5], half_size: [0.5, 0.3], yaw: 0.0, jitter: [0.5, 0.5]}
  - {type: box, center: [3.0, 0.0], half_size: [0.3, 0.4], yaw: 0.0, jitter: [0.4, 0.9]}
start_region: [[-5.5, -2.5], [-4.0, 2.5]]
goal_region: [[4.0, -2.5], [5.5, 2.5]]
swap: true
