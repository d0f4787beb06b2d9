# No attention: the per-hand regressors read the 256-d point features directly.
name: none
seg_key_grad: true   # false: detach the segmentation logits used as attention keys (regression gradients stop at the attention)
