# Training arena 5: a shallow U-shaped trap facing one end region, a local
# minimum of the potential field when approached from the open side.
name: bug_trap
size: [12.0, 6.0]
obstacles:
  - {type: box, center: [0.6, 0.0], half_size: [0.15, 1.3], yaw: 0.0}
  - {type: box, center: [0.05, 1.15], half_size: [0.4, 0.15], yaw: 0.0}
  - {type: box, center: [0.05, -1.15], half_size: [0.4, 0.15], yaw: 0.0}
  - {type: cylinder, center: [-2.8, 1.8], radius: 0.35}
  - {type: cylinder, center: [3.0, -1.6], radius: 0.35}
start_region: [[-5.5, -2.5], [-4.0, 2.5]]
goal_region: [[4.0, -2.5], [5.5, 2.5]]
swap: true
