# Issue 19: does appearance help against the strongest geometry? (docs/study.md, "The tuned study")
#   reidmot study simulated --config docs/study_tuned.yaml --out results/study-tuned --workers 2 --readme README.md
# Reduced to what a shared 2-core machine computes in under an hour: 2 scenarios (crowd, long_occlusion: where the
# issue's checks were made) × 6 test seeds + 3 replication seeds, 150 frames, the colour histogram (no training).
# Fresh seeds throughout: none of them was used while the tracker or the study was developed (100–109 were the
# old test seeds, 100/101 were looked at while the association rules were written, 200–202 trained the ReID
# networks, 300–305 were validation seeds of docs/association.md and issue 20's benchmarks).
# Two families, compared within each:
#   paper: the paper preset's geometry (GIoU ≥ 0, Hungarian, min_hits 5, max_age 10) and its appearance rows,
#          each with the colour histogram's calibrated threshold (0.928: 1 % false matches on seeds 200–202);
#   tuned: the geometry tuned on the validation seeds (random search, `tuning.trials` trials: gate metric and
#          threshold, matcher, gating, min_hits, max_age, output rules), and every appearance design built on it
#          with its own fields tuned with the same number of trials on the same validation seeds.
# The config refuses any overlap of test, replication, validation (tuning and calibration) and training seeds.
name: tuned
frames: 150
scenarios: [crowd, long_occlusion]
seeds: [1000, 1001, 1002, 1003, 1004, 1005]
replication_seeds: [2000, 2001, 2002]   # 3 per scenario: what the machine's share allowed
validation_seeds: [3000, 3001]   # tuning: 2 × 2 = 4 sequences
preset: paper
# the paper family's similarity threshold: the colour histogram's calibrated 1 %-false-match threshold of the
# full study (calibrated on seeds 200–202; README). Calibrating again here would export ≈ 20 000 crops: too slow
# for this machine's share of 2 cores.
tracker: {emb_threshold: 0.928}
associations: [giou, emb, wsum, two_step]
memories: [cma, window]
windows: [10]
models:
  - label: hist
    model: color_histogram
statistics: {interval: t, alpha: 0.05}   # t: benchmarks/study_interval_coverage.py (docs/study.md)
tuning:
  trials: 16   # per row; the 'ambiguous' design has no number of its own to tune: one configuration
  seed: 0
  designs: [two_step/cma, wsum/cma, gallery/cma, ambiguous/cma]
  emb_range: [0.80, 0.99]   # the histogram's similarities: its 1 %-false-match threshold is ≈ 0.93
bootstrap: {resamples: 10000, seed: 0}
figures: null
reid_eval: false   # the histogram's mAP on the test crops: exporting ≈ 20 000 crowd crops is too slow here
