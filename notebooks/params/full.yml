# Parameters of the `full` profile: what `make book` runs.
# A notebook receives only the keys its `parameters` cell declares.
# Each key says which notebooks use it (checked by tests/test_notebooks.py).

n_frames: 400        # used by: 00_quickstart
seed: 0              # used by: 00_quickstart
features_kitti_frames: 5   # used by: 20_features
features_synth_frames: 6   # used by: 20_features
metrics_frames: 3000   # used by: 12_metrics
