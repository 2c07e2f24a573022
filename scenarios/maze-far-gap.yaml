# A wall of overlapping circles whose only gap is at the far end from the straight line (start and target near the ceiling, the gap at the floor).
# Load it with: hppo-uav render --scenario scenarios/maze-far-gap.yaml --out maze-far-gap.png
kind: map
name: maze-far-gap
arena: {length_m: 1000, width_m: 600}
start: {x_m: 40, y_m: 520, heading_deg: 0}
target: {x_m: 950, y_m: 520}
static_threats:
  - {x_m: 520, y_m: 78, radius_m: 38}
  - {x_m: 520, y_m: 143.2, radius_m: 38}
  - {x_m: 520, y_m: 208.5, radius_m: 38}
  - {x_m: 520, y_m: 273.8, radius_m: 38}
  - {x_m: 520, y_m: 339, radius_m: 38}
  - {x_m: 520, y_m: 404.2, radius_m: 38}
  - {x_m: 520, y_m: 469.5, radius_m: 38}
  - {x_m: 520, y_m: 534.8, radius_m: 38}
  - {x_m: 520, y_m: 600, radius_m: 38}
moving_threats: []
