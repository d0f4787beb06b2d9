# Generated two-hand event shards (python -m ev2hands.generate size=quick output_dir=<root>).
_target_: ev2hands.data.SyntheticEventsDataModule
root: data/synthetic/quick
batch_size: 8
num_workers: 0
representation: ${representation.name}
num_points: ${representation.num_points}
counts: ${representation.counts}
lnes_window_us: ${oc.select:representation.window_us,100000}
window: time        # time | count
window_us: 2000
stride_us: 1000
min_events: null
count: 2048
count_stride: null  # events between count-window starts; null = count // 2
label_rule: ${oc.select:representation.label_rule,unanimous}
augment: ${augment}
seed: ${oc.select:seed,0}
verify: quick       # quick | full | none: shard checks against the manifest on open (docs/data.md)
max_val_windows: null  # validate on at most this many windows, evenly spaced over the val split
