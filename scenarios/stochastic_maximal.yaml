# Controlled Öhlins damper imitating the DAF 95 damper on the stochastic road (second-order valve [42], maximal (slow) set).
name: stochastic_maximal
description: PID-controlled Öhlins damper (second-order valve [42], maximal (slow) set) imitating the passive DAF 95 damper, stochastic 'DAF Bricks' road (first-order filtered white noise, seed 1) at 60 km/h for 60 s.
components:
  road:
    fmu: Road
    parameters: {profile: stochastic, speed: 60 km/h, seed: 1}
  vehicle:
    fmu: QuarterTruck
    parameters: {speed: 60 km/h}
  controller:
    fmu: Controller
    parameters: {tuning: optimised, tuning_valve: maximal}
  damper:
    fmu: ControllableDamper
    parameters: {valve: maximal}
connections:
  - road.z -> vehicle.z_road
  - damper.F -> vehicle.F_d
  - vehicle.v -> controller.v
  - damper.F -> controller.F
  - controller.u -> damper.u
  - vehicle.v -> damper.v
  - vehicle.q -> damper.q
experiment: {start: 0.0, stop: 60, step: 0.001, algorithm: gauss-seidel}
record:
  variables: [controller.F_d, damper.F, vehicle.v, vehicle.q, vehicle.a_d, damper.f, controller.u]
  interval: 0.001
metrics:
  rms_F_d: {kind: rms, signal: controller.F_d}
  rms_F: {kind: rms, signal: damper.F}
  rms_a_d: {kind: rms, signal: vehicle.a_d}
  aw_a_d: {kind: comfort_wk, signal: vehicle.a_d}
  rms_err: {kind: rms_err, signal: damper.F, reference: controller.F_d}
  rms_comp: {kind: rms_comp, signal: damper.F, reference: controller.F_d, max_lag: 0.02, lag_step: 0.001}
  ecov_comp: {kind: ecov_comp, signal: damper.F, reference: controller.F_d, max_lag: 0.02, lag_step: 0.001}
expect:
  rms_F_d:
    min: 1393
    max: 3135
    reason: study's passive RMS desired force 2090 N within a factor 1.5 (curves reconstructed)
  ecov_comp:
    max: 0.5
    reason: imitation means the lag-compensated error energy stays well below the desired force's; ECOV_comp = 0.5 is a quarter of its energy, the study's worst case (maximal model, stochastic road, 711 N of 2090 N) is 0.34
