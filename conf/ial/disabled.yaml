# No intersection loss.
name: disabled
weight: 0.0
