# Loss set on real data (paper Eq. 9): 2D reprojection with each recording's own intrinsics, root-relative
# 3D joints, inter-hand, intersection, regulariser; no segmentation term (no labels on real events).
mode: real
weights:
  joints2d: 1.0
  joints_rel: 0.01
  interhand: 100.0
  isec: ${ial.weight}
  reg: 1.0
  presence: 1.0
seg_class_weights: [1.0, 30.0, 30.0, 10.0]
