# Feature-wise attention (paper Eq. 3): segmentation logits are the keys of each hand's attention.
name: feature_wise
seg_key_grad: true   # false: detach the segmentation logits used as attention keys (regression gradients stop at the attention)
