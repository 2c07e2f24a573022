# A long corridor of overlapping circles pointing at the target and closed at its far end; the way is round the outside.
# Load it with: hppo-uav render --scenario scenarios/maze-dead-end.yaml --out maze-dead-end.png
kind: map
name: maze-dead-end
arena: {length_m: 1000, width_m: 600}
start: {x_m: 40, y_m: 300, heading_deg: 0}
target: {x_m: 950, y_m: 300}
static_threats:
  - {x_m: 200, y_m: 220, radius_m: 38}
  - {x_m: 270, y_m: 220, radius_m: 38}
  - {x_m: 340, y_m: 220, radius_m: 38}
  - {x_m: 410, y_m: 220, radius_m: 38}
  - {x_m: 480, y_m: 220, radius_m: 38}
  - {x_m: 550, y_m: 220, radius_m: 38}
  - {x_m: 620, y_m: 220, radius_m: 38}
  - {x_m: 690, y_m: 220, radius_m: 38}
  - {x_m: 760, y_m: 220, radius_m: 38}
  - {x_m: 200, y_m: 380, radius_m: 38}
  - {x_m: 270, y_m: 380, radius_m: 38}
  - {x_m: 340, y_m: 380, radius_m: 38}
  - {x_m: 410, y_m: 380, radius_m: 38}
  - {x_m: 480, y_m: 380, radius_m: 38}
  - {x_m: 550, y_m: 380, radius_m: 38}
  - {x_m: 620, y_m: 380, radius_m: 38}
  - {x_m: 690, y_m: 380, radius_m: 38}
  - {x_m: 760, y_m: 380, radius_m: 38}
  - {x_m: 800, y_m: 220, radius_m: 38}
  - {x_m: 800, y_m: 273.3, radius_m: 38}
  - {x_m: 800, y_m: 326.7, radius_m: 38}
  - {x_m: 800, y_m: 380, radius_m: 38}
moving_threats: []
