# Prophesee Gen4 / IMX636 (1280x720). Intrinsics unknown: same vertical FoV as the training camera
# (f = 1343.5 px), so the 16:9 sides beyond the training camera's 4:3 field of view are dropped.
name: prophesee_gen4
width: 1280
height: 720
K: null
