# The full multi-seed study of issue 11 (docs/study.md):
#   reidmot study simulated --config docs/study_full.yaml --out results/study-full --workers 2 [--backend ray]
# 4 scenarios × 10 held-out seeds × 46 rows (geometry + 3 associations × 5 memories × 3 models).
# The ReID networks are trained on crops of OTHER seeds (200–204, every scenario: 20 sequences), with 20 % of
# the training identities held out as the validation query/gallery that picks the best epoch.
name: full
frames: 150
scenarios: [crossing, crowd, long_occlusion, robot_moving]
seeds: [100, 101, 102, 103, 104, 105, 106, 107, 108, 109]
preset: paper
tracker: {}   # tracker fields set on every row on top of the preset (issue 10: gates, emb_threshold: auto)
associations: [giou, emb, wsum, two_step]
memories: [cma, ema, window]
windows: [1, 10, 50]
models:
  - {label: hist, model: color_histogram}
  - label: r18-paper
    model: resnet18
    dim: 128
    train: {scenarios: [crossing, crowd, long_occlusion, robot_moving], seeds: [200, 201, 202, 203, 204],
            frames: 150, epochs: 30, recipe: paper, input_size: [128, 64]}
  - label: r18-strong
    model: resnet18
    dim: 128
    train: {scenarios: [crossing, crowd, long_occlusion, robot_moving], seeds: [200, 201, 202, 203, 204],
            frames: 150, epochs: 30, recipe: strong_baseline, input_size: [128, 64]}
bootstrap: {resamples: 10000, seed: 0}
