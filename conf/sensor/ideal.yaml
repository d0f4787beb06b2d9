# The ideal sensor: plain ESIM with constant thresholds, no refractory, no noise (the generator's behaviour
# before the sensor model; byte-identical events). See docs/event_simulator.md.
name: ideal
threshold_pos: 0.4
threshold_neg: 0.4
refractory_us: 0
threshold_sigma: 0.0
shot_noise_hz: 0.0
leak_hz: 0.0
log_eps: 1.0e-4
randomize: {}
