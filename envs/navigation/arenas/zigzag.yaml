# Training arena 4 (complex): staggered walls force an S-shaped route.
name: zigzag
size: [12.0, 6.0]
obstacles:
  - {type: box, center: [-2.0, -1.5], half_size: [0.15, 1.5], yaw: 0.0}
  - {type: box, center: [0.5, 1.5], half_size: [0.15, 1.5], yaw: 0.0}
  - {type: box, center: [3.0, -1.5], half_size: [0.15, 1.5], yaw: 0.0}
start_region: [[-5.5, -2.5], [-4.0, 2.5]]
goal_region: [[4.2, -2.5], [5.5, 2.5]]
swap: true
