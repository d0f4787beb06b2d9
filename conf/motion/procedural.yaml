# Procedural action library (ev2hands.synth.motion.actions); sequences cycle through `actions`.
source: procedural
actions: [palm_wave, dorsal_wave, wrist_rotation, articulation, clap, intersection, occlusion, free_style]
# per-action parameter overrides for make_action, e.g. {palm_wave: {frequency: 1.5}}
params: {}
