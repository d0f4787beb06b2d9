# Loss set on synthetic data (paper Sec. 3.4): weights are the paper's; a weight of 0 skips the term.
# Joint terms are in millimetres (as the official code), MANO terms in their own units.
mode: synthetic
weights:
  joints: 0.01
  mano: 10.0
  seg: ${seg.weight}
  interhand: 100.0
  isec: ${ial.weight}
  reg: 1.0
  presence: 1.0
seg_class_weights: [1.0, 30.0, 30.0, 10.0]
