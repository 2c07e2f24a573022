# A fixed map: two static threats leave a gap that a moving threat crosses.
# Load it with: hppo-uav render --scenario scenarios/crossing.yaml --out crossing.png --gif
kind: map
name: crossing
arena: {length_m: 1000, width_m: 600}
start: {x_m: 30, y_m: 150, heading_deg: 30, speed_mps: 10}
target: {x_m: 950, y_m: 550}
static_threats:
  - {x_m: 400, y_m: 180, radius_m: 140}
  - {x_m: 520, y_m: 520, radius_m: 120}
  - {x_m: 800, y_m: 300, radius_m: 60}
moving_threats:
  - {x_m: 470, y_m: 380, radius_m: 40, vx_mps: 0, vy_mps: -2}
  - {x_m: 700, y_m: 520, radius_m: 30, vx_mps: 1.5, vy_mps: -1.5}
