# Loss set on real data (paper Eq. 9): 2D reprojection with each recording's own intrinsics, root-relative
# 3D joints, inter-hand, intersection, regulariser; no segmentation term and no MANO targets.
mode: real
weights:
  joints: 0.0
  joints_rel: 0.01
  joints_2d: 1.0          # λjoints2D, pixels
  mano_orient: 0.0
  mano_pose: 0.0
  mano_shape: 0.0
  mano_transl: 0.0
  seg: 0.0
  interhand_shape: 100.0
  interhand_joints: 100.0
  interhand_transl: 0.0
  intersection: ${ial.weight}
  regularizer: 1.0
  presence: 1.0
seg_class_weights: [1.0, 30.0, 30.0, 10.0]
reg_pose: 0.025
reg_shape: 25.0
