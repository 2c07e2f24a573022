# A fixed map: a slow moving threat drifts across the target and covers it for the first 185 steps (its edge within the
# arrival radius), so a plan must wait (loiter) and arrive after it has drifted off.
# Load it with: hppo-uav render --scenario scenarios/moving-threat-covers-target.yaml --out covers.png --gif
kind: map
name: moving-threat-covers-target
arena: {length_m: 1000, width_m: 600}
start: {x_m: 100, y_m: 300, heading_deg: 0, speed_mps: 10}
target: {x_m: 500, y_m: 300}
static_threats: []
moving_threats:
  - {x_m: 500, y_m: 215, radius_m: 80, vx_mps: 0, vy_mps: 1.0}
