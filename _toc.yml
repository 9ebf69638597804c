# Table of contents. Every notebook listed here is executed by
# `dynlcd book execute` (papermill) before `jupyter-book build` renders it.
format: jb-book
root: book/intro
parts:
  - caption: Getting started
    chapters:
      - file: notebooks/00_quickstart
  - caption: Data and evaluation
    chapters:
      - file: book/data_and_evaluation
        sections:
          - file: notebooks/10_synthetic_world
          - file: notebooks/11_ground_truth
          - file: notebooks/12_metrics
  - caption: "Paper 1: dynamic-object suppression"
    chapters:
      - file: book/seed001
        sections:
          - file: notebooks/20_features
          - file: notebooks/21_dyn_crosspath
          - file: notebooks/22_dyn_persistence
          - file: notebooks/23_dyn_rank_ema
          - file: notebooks/24_dyn_fusion
          - file: notebooks/25_dyn_detection
          - file: notebooks/26_netvlad_retrieval
          - file: notebooks/27_verification
          - file: notebooks/28_seed001_tables
          - file: notebooks/28a_baseline_diagnosis
          - file: notebooks/28b_kitti_trajectory
          - file: notebooks/29_run_and_eval
          - file: book/realtime
  - caption: "Paper 2: ROMS sequence matching"
    chapters:
      - file: book/seed002
        sections:
          - file: notebooks/30_roms_solver
          - file: notebooks/31_roms_nordland
          - file: notebooks/32_roms_parameters
          - file: notebooks/33_roms_synthetic
          - file: notebooks/35_single_image_baselines
  - caption: "Paper 3: fixed-partition SURF"
    chapters:
      - file: book/seed004
        sections:
          - file: notebooks/40_surf
          - file: notebooks/41_partition_table1
          - file: notebooks/42_bayes_filter
  - caption: Reproduction and your data
    chapters:
      - file: notebooks/90_scorecard
      - file: book/run_on_your_data
        sections:
          - file: notebooks/91_parameters
          - file: book/running_at_scale
  - caption: Reference
    chapters:
      - file: book/conventions
      - file: book/api
  - caption: Back matter
    chapters:
      - file: book/bibliography
