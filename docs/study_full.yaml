# The full multi-seed study of issue 11 (docs/study.md):
#   reidmot study simulated --config docs/study_full.yaml --out results/study-full --workers 2 [--backend ray]
# 4 scenarios × 10 held-out test seeds × 46 rows (geometry + 3 associations × 5 memories × 3 models).
# Every appearance row uses its model's calibrated threshold (emb_threshold: auto, 1 % false-match rate):
# the trained networks are calibrated on their training seeds' held-out identities, the colour histogram on
# crops of the same training seeds. The ReID networks are trained on crops of OTHER seeds (200–202, every
# scenario: 12 sequences, ≈ 210 identities): 20 % of those identities are held out (calibration and the final
# check), 10 % of the rest pick the best epoch; the test seeds are never seen before their cells run.
name: full
frames: 150
scenarios: [crossing, crowd, long_occlusion, robot_moving]
seeds: [100, 101, 102, 103, 104, 105, 106, 107, 108, 109]
preset: paper
tracker: {emb_threshold: auto}   # tracker fields set on every row on top of the preset
associations: [giou, emb, wsum, two_step]
memories: [cma, ema, window]
windows: [1, 10, 50]
models:
  - label: hist
    model: color_histogram
    calibrate: {scenarios: [crossing, crowd, long_occlusion, robot_moving], seeds: [200, 201, 202], frames: 150}
  - label: r18-paper
    model: resnet18
    dim: 128
    # the paper's recipe (AdamW 1e-3, margin 1, warm-up + plateau), shortened to a CPU budget
    train: {scenarios: [crossing, crowd, long_occlusion, robot_moving], seeds: [200, 201, 202], frames: 150,
            epochs: 10, recipe: paper, input_size: [64, 32], warmup_epochs: 2, plateau_patience: 3}
  - label: r18-strong
    model: resnet18
    dim: 128
    # Luo et al.'s strong baseline (Adam 3.5e-4, margin 0.3, label smoothing, step decay), same budget
    train: {scenarios: [crossing, crowd, long_occlusion, robot_moving], seeds: [200, 201, 202], frames: 150,
            epochs: 10, recipe: strong_baseline, input_size: [64, 32], warmup_epochs: 2, milestones: [6, 8]}
bootstrap: {resamples: 10000, seed: 0}
# The paper's three figures (docs/study.md, "The paper's figures"): every (model, d) point trained from scratch
# (no ImageNet weights offline) for 3 epochs on crops of seeds 200–201 (simulated for the study anyway), mAP on
# the identities of test seeds 100–101 and on the real KITTI crops; OSNet x0.25 Market/MSMT17 weights before and
# after 3 epochs of fine-tuning on the simulator's crops; FPS per backend, 1 thread, batch 1.
figures:
  train: {scenarios: [crossing, crowd, long_occlusion, robot_moving], seeds: [200, 201], frames: 150}
  test: {scenarios: [crossing, crowd, long_occlusion, robot_moving], seeds: [100, 101], frames: 150}
  recipe: paper
  epochs: 3
  input_size: [64, 32]
  zoo: [resnet18, resnet50, mobilenet_v2, mobilenet_v3_small, vit_b_16, vit_b_32, swin_t, mgn, osnet_x0_25]
  dims: {models: [resnet18, mobilenet_v2, mobilenet_v3_small, mgn], values: [128, 256, 512, 1024, 2048]}
  domain: {finetune_epochs: 3, input_size: [128, 64]}
  fps: {backends: [torch, onnxruntime], threads: 1, batch: 1}
