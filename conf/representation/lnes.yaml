# EventHands LNES image: 2 polarity channels, latest-timestamp normalisation over window_us.
name: lnes
channels: 2
num_points: 2048
counts: raw
window_us: 100000
# network that reads this representation (ev2hands.model.build_network name): the EventHands-style CNN
network: lnes
