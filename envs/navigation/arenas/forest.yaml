# Unseen arena: round obstacles only, jittered like trees in a forest.
name: forest
size: [12.0, 6.0]
obstacles:
  - {type: cylinder, center: [-3.0, 1.5], radius: 0.3, jitter: [0.3, 0.3]}
  - {type: cylinder, center: [-3.0, -1.5], radius: 0.4, jitter: [0.3, 0.3]}
  - {type: cylinder, center: [-1.5, 0.0], radius: 0.35, jitter: [0.3, 0.3]}
  - {type: cylinder, center: [-1.5, 2.2], radius: 0.25, jitter: [0.2, 0.2]}
  - {type: cylinder, center: [-1.5, -2.2], radius: 0.25, jitter: [0.2, 0.2]}
  - {type: cylinder, center: [0.0, 1.4], radius: 0.4, jitter: [0.3, 0.3]}
  - {type: cylinder, center: [0.0, -1.4], radius: 0.3, jitter: [0.3, 0.3]}
  - {type: cylinder, center: [1.5, 0.0], radius: 0.45, jitter: [0.3, 0.3]}
  - {type: cylinder, center: [1.5, 2.2], radius: 0.25, jitter: [0.2, 0.2]}
  - {type: cylinder, center: [1.5, -2.2], radius: 0.25, jitter: [0.2, 0.2]}
  - {type: cylinder, center: [3.0, 1.5], radius: 0.35, jitter: [0.3, 0.3]}
  - {type: cylinder, center: [3.0, -1.5], radius: 0.3, jitter: [0.3, 0.3]}
start_region: [[-5.5, -2.5], [-4.2, 2.5]]
goal_region: [[4.2, -2.5], [5.5, 2.5]]
swap: true
