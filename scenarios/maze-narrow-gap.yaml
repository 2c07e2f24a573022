# A wall of overlapping circles across the arena with one gap of 40 m, on the straight line.
# Load it with: hppo-uav render --scenario scenarios/maze-narrow-gap.yaml --out maze-narrow-gap.png
kind: map
name: maze-narrow-gap
arena: {length_m: 1000, width_m: 600}
start: {x_m: 40, y_m: 300, heading_deg: 0}
target: {x_m: 950, y_m: 300}
static_threats:
  - {x_m: 500, y_m: 0, radius_m: 38}
  - {x_m: 500, y_m: 60.5, radius_m: 38}
  - {x_m: 500, y_m: 121, radius_m: 38}
  - {x_m: 500, y_m: 181.5, radius_m: 38}
  - {x_m: 500, y_m: 242, radius_m: 38}
  - {x_m: 500, y_m: 358, radius_m: 38}
  - {x_m: 500, y_m: 418.5, radius_m: 38}
  - {x_m: 500, y_m: 479, radius_m: 38}
  - {x_m: 500, y_m: 539.5, radius_m: 38}
  - {x_m: 500, y_m: 600, radius_m: 38}
moving_threats: []
