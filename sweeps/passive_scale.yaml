# Which passive damper can the controlled Öhlins imitate well? Scale of the passive curve x valve model.
name: passive_scale
base: ../scenarios/stochastic_first_order.yaml
experiment: {stop: 10}
grid:
  controller.scale: [0.6, 0.8, 1.0, 1.2, 1.4]
  damper.valve: [first_order, nominal, maximal]
metrics: [rms_comp, ecov_comp, rms_a_d, rms_F_d]
