# The window's raw events as points (x, y, t, p), sampled to num_points.
name: raw
channels: 4
num_points: 2048
counts: raw
