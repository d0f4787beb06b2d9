# Segmentation supervision (L_seg, weight 1): per-point classes from the synthetic labels.
name: supervised
weight: 1.0
