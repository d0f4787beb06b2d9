# Feature-wise attention (paper Eq. 3): segmentation logits are the keys of each hand's attention.
name: feature_wise
