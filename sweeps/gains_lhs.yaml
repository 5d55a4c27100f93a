# Latin-hypercube sample of PID gains (manual tuning) with the nominal valve on the stochastic road.
name: gains_lhs
base: ../scenarios/stochastic_nominal.yaml
experiment: {stop: 10}
lhs:
  n: 16
  seed: 1
  ranges:
    controller.K_p: [0.2, 2.0]
    controller.K_i: [0.003, 0.05]
    controller.K_d: [0.0, 0.006]
fixed: {controller.tuning: manual}
metrics: [rms_comp, rms_a_d]
