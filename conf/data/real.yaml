# Ev2Hands-R pickles (subject_<id>_event.pickle, hands_<id>_event.pickle) or AEDAT4 + <stem>.npz GT.
_target_: ev2hands.data.RealEventsDataModule
root: data/ev2hands_r
train_subjects: [3, 4]
val_subjects: []
test_subjects: [1, 2, 5]
batch_size: 8
num_workers: 0
representation: ${representation.name}
num_points: ${representation.num_points}
counts: ${representation.counts}
lnes_window_us: ${oc.select:representation.window_us,100000}
window_us: 2000
stride_us: 1000
min_events: 2048
undistort: true
augment: ${augment}
seed: ${oc.select:seed,0}
max_val_windows: null  # validate on at most this many windows, evenly spaced over the val split
