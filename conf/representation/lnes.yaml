# EventHands LNES image: 2 polarity channels, latest-timestamp normalisation over window_us.
name: lnes
channels: 2
num_points: 2048
counts: raw
window_us: 100000
