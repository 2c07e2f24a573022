# Generator settings: like paper-15 but with 20 threats of at most 120 m radius.
kind: generator
name: dense-20
arena: {length_m: 1000, width_m: 600}
start_box: {x_m: [0, 60], y_m: [0, 300]}
target_box: {x_m: [900, 1000], y_m: [500, 600]}
static_threats: 10
moving_threats: 10
radius_m: [10, 120]
threat_speed_mps: 2.0
