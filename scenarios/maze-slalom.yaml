# Three walls of overlapping circles with their gaps at alternate ends: floor, ceiling, floor.
# Load it with: hppo-uav render --scenario scenarios/maze-slalom.yaml --out maze-slalom.png
kind: map
name: maze-slalom
arena: {length_m: 1000, width_m: 600}
start: {x_m: 40, y_m: 300, heading_deg: 0}
target: {x_m: 950, y_m: 300}
static_threats:
  - {x_m: 250, y_m: 88, radius_m: 38}
  - {x_m: 250, y_m: 152, radius_m: 38}
  - {x_m: 250, y_m: 216, radius_m: 38}
  - {x_m: 250, y_m: 280, radius_m: 38}
  - {x_m: 250, y_m: 344, radius_m: 38}
  - {x_m: 250, y_m: 408, radius_m: 38}
  - {x_m: 250, y_m: 472, radius_m: 38}
  - {x_m: 250, y_m: 536, radius_m: 38}
  - {x_m: 250, y_m: 600, radius_m: 38}
  - {x_m: 500, y_m: 0, radius_m: 38}
  - {x_m: 500, y_m: 64, radius_m: 38}
  - {x_m: 500, y_m: 128, radius_m: 38}
  - {x_m: 500, y_m: 192, radius_m: 38}
  - {x_m: 500, y_m: 256, radius_m: 38}
  - {x_m: 500, y_m: 320, radius_m: 38}
  - {x_m: 500, y_m: 384, radius_m: 38}
  - {x_m: 500, y_m: 448, radius_m: 38}
  - {x_m: 500, y_m: 512, radius_m: 38}
  - {x_m: 750, y_m: 88, radius_m: 38}
  - {x_m: 750, y_m: 152, radius_m: 38}
  - {x_m: 750, y_m: 216, radius_m: 38}
  - {x_m: 750, y_m: 280, radius_m: 38}
  - {x_m: 750, y_m: 344, radius_m: 38}
  - {x_m: 750, y_m: 408, radius_m: 38}
  - {x_m: 750, y_m: 472, radius_m: 38}
  - {x_m: 750, y_m: 536, radius_m: 38}
  - {x_m: 750, y_m: 600, radius_m: 38}
moving_threats: []
