# The window's raw events as points (x, y, t, p), sampled to num_points.
name: raw
channels: 4
num_points: 2048
counts: raw
# network that reads this representation (ev2hands.model.build_network name)
network: ev2hands
