# Per-hand presence thresholds on validation windows (docs/tracking.md, "Presence calibration"):
#   python -m ev2hands.calibrate_presence data.root=DIR [ckpt_path=CKPT] [rule=fpr max_false_positive_rate=0.05]
#       [output_dir=DIR] [write_checkpoint=CALIBRATED.ckpt]
# The data, windows and representation are set up exactly as ev2hands.evaluate does (conf/eval.yaml).
defaults:
  - eval
  - _self_

name: calibrate_presence
split: val                      # val | test: whose windows the thresholds are chosen on
rule: balanced_accuracy         # balanced_accuracy | fpr (lowest threshold with FPR <= max_false_positive_rate)
max_false_positive_rate: 0.05   # the fpr rule's bound on the absent windows
min_balanced_accuracy: 0.6      # balanced_accuracy rule: a hand below this keeps 0.5 (an uninformative head)
hysteresis_logit: 0.4054651     # on/off = sigmoid(logit(threshold) +- this); log(1.5): 0.5 -> 0.4 / 0.6
output_dir: null                # presence_calibration.json goes here; null: ./calibrate_presence
write_checkpoint: null          # a path: a copy of the checkpoint with hyper_parameters.presence_calibration
