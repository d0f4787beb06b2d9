# Event cloud (paper Sec. 3.2): one point per active pixel (x, y, mean t, P, N), resampled to num_points.
name: ec
channels: 5
num_points: 2048
# raw: P/N are event counts (official code); normalized: divided by the pixel's event count (paper text)
counts: raw
# per-point labels: unanimous (a pixel whose events disagree -> class 3) or majority (> half, else 3)
label_rule: unanimous
# network that reads this representation (ev2hands.model.build_network name)
network: ev2hands
