# Parameters of the `smoke` profile: what `make test` (and CI) runs.
# Each notebook should finish in under about two minutes with these.
# A notebook receives only the keys its `parameters` cell declares.
# Each key says which notebooks use it (checked by tests/test_notebooks.py).

quick_frames: 70   # used by: 00_quickstart

features_conf: smoke   # used by: 20_features
metrics_conf: smoke   # used by: 12_metrics
gt_conf: smoke   # used by: 11_ground_truth
surf_conf: smoke   # used by: 40_surf
dyn_frames: 20   # used by: 21_dyn_crosspath, 22_dyn_persistence, 23_dyn_rank_ema, 24_dyn_fusion
dyn_ratio: 0.3   # used by: 21_dyn_crosspath, 22_dyn_persistence, 23_dyn_rank_ema, 24_dyn_fusion
dyn_seed: 11   # used by: 21_dyn_crosspath, 22_dyn_persistence, 23_dyn_rank_ema, 24_dyn_fusion
dyn_conf: smoke   # used by: 21_dyn_crosspath, 22_dyn_persistence, 23_dyn_rank_ema, 24_dyn_fusion
det_train_frames: 15   # used by: 25_dyn_detection
det_test_frames: 12   # used by: 25_dyn_detection
det_ratios: [0.1, 0.3]   # used by: 25_dyn_detection
det_conf: smoke   # used by: 25_dyn_detection
fp_conf: smoke   # used by: 41_partition_table1
gal_bayes_methods: ["fixed"]   # used by: 41_partition_table1
gal_bayes_conf: smoke   # used by: 41_partition_table1, 42_bayes_filter
verify_conf: smoke   # used by: 27_verification
netvlad_conf: smoke   # used by: 26_netvlad_retrieval
fb_conf: smoke   # used by: 42_bayes_filter
lcd_table3: smoke   # used by: 28_seed001_tables
lcd_table3_low: smoke-kitti-like   # used by: 28_seed001_tables
lcd_workers: 0   # used by: 28_seed001_tables
lcd_gallery: smoke   # used by: 28_seed001_tables
lcd_gallery_config: fast   # used by: 28_seed001_tables
lcd_fig7: smoke   # used by: 28_seed001_tables
lcd_table2: smoke   # used by: 28_seed001_tables
lcd_threads: 1   # used by: 28_seed001_tables
lcd_realtime: smoke   # used by: 28_seed001_tables
bd_before: smoke   # used by: 28a_baseline_diagnosis
bd_regime: regime-smoke   # used by: 28a_baseline_diagnosis
bd_calibration: smoke   # used by: 28a_baseline_diagnosis
bd_ground: smoke   # used by: 28a_baseline_diagnosis
bd_threads: 1   # used by: 28a_baseline_diagnosis
bd_workers: 0   # used by: 28a_baseline_diagnosis
kt_conf: smoke   # used by: 28b_kitti_trajectory
kt_gallery: smoke   # used by: 28b_kitti_trajectory
kt_gallery_config: fast   # used by: 28b_kitti_trajectory
kt_threads: 1   # used by: 28b_kitti_trajectory
kt_cues: smoke   # used by: 28b_kitti_trajectory
kt_source: synthetic   # used by: 28b_kitti_trajectory
synth_seed: 0   # used by: 10_synthetic_world
synth_frames: 24   # used by: 10_synthetic_world
synth_share_ratios: [0.0, 0.2]   # used by: 10_synthetic_world
synth_share_frames: 6   # used by: 10_synthetic_world
synth_share_presets: [kitti-like, corridor]   # used by: 10_synthetic_world
synth_mt_frames: 6   # used by: 10_synthetic_world
synth_kitti_frames: 4   # used by: 10_synthetic_world
synth_calibration: smoke   # used by: 10_synthetic_world
cli_frames: 70   # used by: 29_run_and_eval
cli_seed: 101   # used by: 29_run_and_eval
cli_config: fast   # used by: 29_run_and_eval
roms_conf: smoke   # used by: 31_roms_nordland, 32_roms_parameters, 33_roms_synthetic
roms_solver_conf: smoke   # used by: 30_roms_solver
gal_seq_conf: smoke   # used by: 31_roms_nordland, 32_roms_parameters, 33_roms_synthetic
roms_stretches: [[0, 150], [894, 150]]   # used by: 31_roms_nordland, 32_roms_parameters
roms_synth_frames: 100   # used by: 33_roms_synthetic
roms_synth_seed: 0   # used by: 33_roms_synthetic
roms_synth_size: [128, 64]   # used by: 33_roms_synthetic
si_conf: smoke   # used by: 31_roms_nordland, 35_single_image_baselines
gal_frames: 70   # used by: 35_single_image_baselines
gal_seed: 101   # used by: 35_single_image_baselines
gal_config: fast   # used by: 35_single_image_baselines
