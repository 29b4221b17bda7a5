# Unseen arena: three rooms joined by doors at different heights, with furniture.
name: office
size: [12.0, 6.0]
obstacles:
  - {type: box, center: [-2.0, -1.6], half_size: [0.1, 1.4], yaw: 0.0}
  - {type: box, center: [-2.0, 2.3], half_size: [0.1, 0.7], yaw: 0.0}
  - {type: box, center: [2.0, 1.6], half_size: [0.1, 1.4], yaw: 0.0}
  - {type: box, center: [2.0, -2.3], half_size: [0.1, 0.7], yaw: 0.0}
  - {type: box, center: [0.0, 2.2], half_size: [0.8, 0.4], yaw: 0.0}
  - {type: box, center: [-3.8, -2.3], half_size: [0.6, 0.35], yaw: 0.0}
  - {type: cylinder, center: [0.0, -1.0], radius: 0.45}
  - {type: cylinder, center: [3.8, 2.2], radius: 0.3}
start_region: [[-5.5, -2.5], [-4.2, 2.5]]
goal_region: [[4.2, -2.5], [5.5, 2.5]]
swap: true
