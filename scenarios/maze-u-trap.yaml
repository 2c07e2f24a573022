# A U of overlapping circles opening towards the start, the target straight behind it: the straight line leads into the trap.
# Load it with: hppo-uav render --scenario scenarios/maze-u-trap.yaml --out maze-u-trap.png
kind: map
name: maze-u-trap
arena: {length_m: 1000, width_m: 600}
start: {x_m: 40, y_m: 300, heading_deg: 0}
target: {x_m: 950, y_m: 300}
static_threats:
  - {x_m: 650, y_m: 160, radius_m: 38}
  - {x_m: 650, y_m: 230, radius_m: 38}
  - {x_m: 650, y_m: 300, radius_m: 38}
  - {x_m: 650, y_m: 370, radius_m: 38}
  - {x_m: 650, y_m: 440, radius_m: 38}
  - {x_m: 370, y_m: 160, radius_m: 38}
  - {x_m: 440, y_m: 160, radius_m: 38}
  - {x_m: 510, y_m: 160, radius_m: 38}
  - {x_m: 580, y_m: 160, radius_m: 38}
  - {x_m: 650, y_m: 160, radius_m: 38}
  - {x_m: 370, y_m: 440, radius_m: 38}
  - {x_m: 440, y_m: 440, radius_m: 38}
  - {x_m: 510, y_m: 440, radius_m: 38}
  - {x_m: 580, y_m: 440, radius_m: 38}
  - {x_m: 650, y_m: 440, radius_m: 38}
moving_threats: []
