# Reach-avoid with two drones (Fly-by-Logic map0): go around the no-fly box to the goal.
name: reach-avoid-2
frame: enu
origin: {lat: 47.397742, lon: 8.545594, alt: 488.0}
period: 1.0
sample_rate: 20
horizon: 6.0
workspace: {min: [-2, -2, 0], max: [2, 2, 2]}
limits: {v_max: 0.751, a_max: 1.0}
separation: 0.2
trajectory: free-velocity
sets:
  unsafe: {box: {min: [-1, -1, 0], max: [1, 1, 1.5]}}
  goal:   {box: {min: [1.5, 1.5, 0.5], max: [2, 2, 1]}}
drones:
  - {id: d1, start: [-1.5, -1.5, 1.75]}
  - {id: d2, start: [-1.8, 0.5, 1.75]}
spec: |
  forall d: G[0,6] !(d in unsafe) & F[0,6] (d in goal)
