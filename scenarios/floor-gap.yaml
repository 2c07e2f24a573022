# A wall of touching circles across the arena whose only gap is at the floor, the target near the
# ceiling behind it (the map of the planner issue: the old planner found no plan here).
# Load it with: hppo-uav render --scenario scenarios/floor-gap.yaml --out floor-gap.png
kind: map
name: floor-gap
start: {x_m: 35, y_m: 220, heading_deg: 20}
target: {x_m: 930, y_m: 540}
static_threats:
  - {x_m: 430, y_m: 178, radius_m: 38}
  - {x_m: 430, y_m: 248, radius_m: 38}
  - {x_m: 430, y_m: 318, radius_m: 38}
  - {x_m: 430, y_m: 388, radius_m: 38}
  - {x_m: 430, y_m: 458, radius_m: 38}
  - {x_m: 430, y_m: 528, radius_m: 38}
  - {x_m: 430, y_m: 598, radius_m: 38}
moving_threats: []
