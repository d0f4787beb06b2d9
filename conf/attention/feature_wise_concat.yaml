# Feature-wise attention (Eq. 3) whose per-hand regressors read [F ‖ H]: each point's event features F with
# that hand's 4-d attention output H appended (the paper's regressors read H alone). docs/model.md.
name: feature_wise_concat
seg_key_grad: true   # false: detach the segmentation logits used as attention keys (regression gradients stop at the attention)
