# The recording's camera: size (and K where stored: ev2hands shards, .npz with K, Ev2Hands-R pickles) from
# the file; unknown intrinsics -> the training camera's vertical field of view, principal point centred.
name: from_file
width: null
height: null
K: null
