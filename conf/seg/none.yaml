# No segmentation supervision: the branch learns through the attention only (or not at all without it).
name: none
weight: 0.0
