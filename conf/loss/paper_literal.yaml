# The paper's literal synthetic loss set (Sec. 3.4), loss=paper_literal: λβ = 25 in L_reg beside λ_MANO = 10 on
# β − β_gt pulls β to about 0.29× its GT (10 / (10 + 25)), 4.5 mm of joint error at the optimum on the
# stand-in (benchmarks/bench_beta_bias.py, docs/losses_metrics.md). The default loss=synthetic drops λβ.
# A weight of 0 skips the term entirely.
# Joint terms are on millimetres (as the official code); the intersection term keeps LossSet's defaults
# (sigma 0.5, exponent 8: the official magnitude).
mode: synthetic
weights:
  joints: 0.01            # λjoints, absolute 3D joints (per-joint Euclidean distance, mm)
  joints_rel: 0.01        # λjoints, root-relative 3D joints (per-joint Euclidean distance, mm)
  joints_2d: 0.0
  mano_orient: 10.0       # λMANO: ℓ2 on R
  mano_pose: 10.0         # ℓ2 on θ (PCA)
  mano_shape: 10.0        # ℓ2 on β
  mano_transl: 10.0       # ℓ1 on t (metres)
  seg: ${seg.weight}      # λseg (seg=supervised: 1, seg=none: 0)
  interhand_shape: 100.0  # λinterhand (both hands present)
  interhand_joints: 100.0
  interhand_transl: 100.0
  intersection: ${ial.weight}  # λisec (ial=enabled: 100, ial=disabled: 0)
  regularizer: 1.0        # L_reg (λθ = 0.025, λβ = 25 inside)
  presence: 1.0           # per-hand presence BCE (beyond the paper)
seg_class_weights: [1.0, 30.0, 30.0, 10.0]
reg_pose: 0.025
reg_shape: 25.0
seg_warmup_steps: 0     # first N steps: every term but seg ramps linearly from 0 (0: off, the paper)
