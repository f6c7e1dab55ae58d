# The planner tests' urban mission: four drones, 60 s, three buildings as no-fly boxes; d1 and d2
# deliver to two rooftops (holding 3 s) and return to base; d3 and d4 patrol the west and
# east sides (each visited within every 20 s); 3 m apart.
name: urban-4
frame: enu
origin: {lat: 47.397742, lon: 8.545594, alt: 488.0}
period: 1.0
sample_rate: 10
horizon: 60.0
workspace: {min: [0, 0, 0], max: [100, 100, 40]}
limits: {v_max: 5.0, a_max: 2.0}
separation: 3.0
trajectory: free-velocity
sets:
  tower_a: {box: {min: [30, 30, 0], max: [45, 45, 30]}}
  tower_b: {box: {min: [60, 20, 0], max: [75, 40, 20]}}
  tower_c: {box: {min: [50, 60, 0], max: [70, 75, 25]}}
  roof_b:  {box: {min: [64, 26, 21], max: [71, 34, 25]}}
  roof_c:  {box: {min: [56, 64, 26], max: [64, 71, 30]}}
  base:    {box: {min: [5, 5, 0], max: [15, 15, 5]}}
  west:    {box: {min: [2, 40, 10], max: [12, 60, 20]}}
  east:    {box: {min: [88, 40, 10], max: [98, 60, 20]}}
drones:
  - {id: d1, start: [8, 8, 1]}
  - {id: d2, start: [12, 8, 1]}
  - {id: d3, start: [8, 12, 1]}
  - {id: d4, start: [12, 12, 1]}
spec: |
  (forall d: G[0,60] !(d in tower_a) & G[0,60] !(d in tower_b) & G[0,60] !(d in tower_c))
  & F[0,30] G[0,3] (d1 in roof_b) & F[35,60] (d1 in base)
  & F[0,30] G[0,3] (d2 in roof_c) & F[35,60] (d2 in base)
  & G[0,40] F[0,20] (d3 in west)
  & G[0,40] F[0,20] (d4 in east)
