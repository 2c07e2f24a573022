# A fixed map: a slow moving threat drifts across the target and covers the whole arrival circle
# from step 25 to 125 (the straight flight would arrive at about 31 s), so a plan must wait
# (loiter) and arrive after it has drifted off.
# Load it with: hppo-uav render --scenario scenarios/moving-threat-covers-target.yaml --out covers.png --gif
kind: map
name: moving-threat-covers-target
arena: {length_m: 1000, width_m: 600}
start: {x_m: 40, y_m: 300, heading_deg: 0, speed_mps: 10}
target: {x_m: 500, y_m: 300}
static_threats: []
moving_threats:
  - {x_m: 500, y_m: 150, radius_m: 120, vx_mps: 0, vy_mps: 2.0}
