# Parameters of the `smoke` profile: what `make test` (and CI) runs.
# Each notebook should finish in under about two minutes with these.
# A notebook receives only the keys its `parameters` cell declares.
# Each key says which notebooks use it (checked by tests/test_notebooks.py).

quick_frames: 70   # used by: 00_quickstart

features_kitti_frames: 2   # used by: 20_features
features_synth_frames: 2   # used by: 20_features
metrics_frames: 1000   # used by: 12_metrics
surf_kitti_frames: [0]   # used by: 40_surf
surf_rotations: [0, 30, 45, 90]   # used by: 40_surf
surf_scales: [0.7, 1.5]   # used by: 40_surf
surf_viewpoints: [0.2, 0.4]   # used by: 40_surf
surf_blurs: [2.0]   # used by: 40_surf
surf_gains: [0.5, 1.5]   # used by: 40_surf
dyn_frames: 20   # used by: 21_dyn_crosspath, 22_dyn_persistence, 23_dyn_rank_ema, 24_dyn_fusion
dyn_ratio: 0.3   # used by: 21_dyn_crosspath, 22_dyn_persistence, 23_dyn_rank_ema, 24_dyn_fusion
dyn_seed: 11   # used by: 21_dyn_crosspath, 22_dyn_persistence, 23_dyn_rank_ema, 24_dyn_fusion
dyn_extractor: builtin   # used by: 21_dyn_crosspath, 22_dyn_persistence, 23_dyn_rank_ema, 24_dyn_fusion
det_train_frames: 15   # used by: 25_dyn_detection
det_test_frames: 12   # used by: 25_dyn_detection
det_ratios: [0.1, 0.3]   # used by: 25_dyn_detection
det_extractors: [builtin]   # used by: 25_dyn_detection
fp_counts: [4, 6]   # used by: 41_partition_table1
fp_cells: []   # used by: 41_partition_table1
fp_per_cell: []   # used by: 41_partition_table1
fp_synth_frames: 0   # used by: 41_partition_table1
fp_corridor_frames: 130   # used by: 41_partition_table1
fp_corridor_step: 2.0   # used by: 41_partition_table1
fp_corridor_seed: 0   # used by: 41_partition_table1
verify_trials: 5   # used by: 27_verification
verify_seed: 0   # used by: 27_verification
netvlad_clusters: 16   # used by: 26_netvlad_retrieval
netvlad_seed: 0   # used by: 26_netvlad_retrieval
netvlad_epochs: 3   # used by: 26_netvlad_retrieval
fb_grid: 6   # used by: 42_bayes_filter
lcd_frames: 70   # used by: 28_seed001_tables
lcd_step: 4.0   # used by: 28_seed001_tables
lcd_train_seed: 101   # used by: 28_seed001_tables
lcd_train_ratio: 0.15   # used by: 28_seed001_tables
lcd_test_seeds: [201]   # used by: 28_seed001_tables
lcd_test_ratios: [0.3]   # used by: 28_seed001_tables
lcd_config: town   # used by: 28_seed001_tables
lcd_threads: 1   # used by: 28_seed001_tables
lcd_baselines: false   # used by: 28_seed001_tables
lcd_train_epochs: 1   # used by: 28_seed001_tables
kt_sequence: "00"   # used by: 28b_kitti_trajectory
kt_start: 0   # used by: 28b_kitti_trajectory
kt_frames: 1700   # used by: 28b_kitti_trajectory
kt_step: 10.0   # used by: 28b_kitti_trajectory
kt_seed: 11   # used by: 28b_kitti_trajectory
kt_dynamic_ratio: 0.3   # used by: 28b_kitti_trajectory
kt_config: fast   # used by: 28b_kitti_trajectory
kt_threads: 1   # used by: 28b_kitti_trajectory
kt_n_boot: 300   # used by: 28b_kitti_trajectory
kt_train_sequences: ["06"]   # used by: 28b_kitti_trajectory
kt_train_seed: 12   # used by: 28b_kitti_trajectory
kt_train_epochs: 2   # used by: 28b_kitti_trajectory
synth_seed: 0   # used by: 10_synthetic_world
synth_frames: 24   # used by: 10_synthetic_world
synth_share_ratios: [0.0, 0.2]   # used by: 10_synthetic_world
synth_share_frames: 6   # used by: 10_synthetic_world
synth_share_presets: [town-loop, corridor]   # used by: 10_synthetic_world
synth_mt_frames: 6   # used by: 10_synthetic_world
synth_kitti_frames: 4   # used by: 10_synthetic_world
cli_frames: 70   # used by: 29_run_and_eval
cli_seed: 101   # used by: 29_run_and_eval
cli_config: fast   # used by: 29_run_and_eval
roms_seed: 0   # used by: 30_roms_solver, 31_roms_nordland, 32_roms_parameters
roms_solver_m: 60   # used by: 30_roms_solver
roms_solver_n: 120   # used by: 30_roms_solver
roms_solver_s: 10   # used by: 30_roms_solver
roms_solver_trials: 1   # used by: 30_roms_solver
roms_places: 500   # used by: 31_roms_nordland
roms_val_fraction: 0.3   # used by: 31_roms_nordland
roms_modalities: [intensity, ldb, gist, hog]   # used by: 31_roms_nordland
roms_seq_len: 10   # used by: 31_roms_nordland, 32_roms_parameters, 33_roms_synthetic
roms_pca: 64   # used by: 31_roms_nordland, 32_roms_parameters, 33_roms_synthetic
roms_lambda_grid: [0.05, 0.2]   # used by: 31_roms_nordland, 32_roms_parameters, 33_roms_synthetic
roms_tol: 0.001   # used by: 31_roms_nordland, 32_roms_parameters, 33_roms_synthetic
roms_study_places: 200   # used by: 32_roms_parameters
roms_seq_lengths: [5, 10]   # used by: 32_roms_parameters
roms_study_modalities: [intensity, hog, orb-bow, alike]   # used by: 32_roms_parameters
roms_synth_frames: 100   # used by: 33_roms_synthetic
roms_synth_seed: 0   # used by: 33_roms_synthetic
roms_synth_size: [128, 64]   # used by: 33_roms_synthetic
fp_slam_mode: false   # used by: 41_partition_table1
si_conf: smoke   # used by: 35_single_image_baselines
gal_frames: 70   # used by: 35_single_image_baselines
gal_seed: 101   # used by: 35_single_image_baselines
gal_config: fast   # used by: 35_single_image_baselines
