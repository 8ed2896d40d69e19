"""The paper's question on the simulator: does appearance help when people hide behind occluders?

1. simulate held-out test sequences of a scenario (default ``long_occlusion``) with camera images;
2. unless ReID weights are given, simulate *other* sequences (other seeds, other identities), export
   their ground-truth crops as a Market-1501-style folder and train a small ReID network on them (CPU);
3. run the strategy × memory grid (geometry, appearance only, weighted sum, 2-step) on the test
   sequences with the trained embedder and print/write the table (Markdown, CSV, JSON).
"""

from __future__ import annotations

from pathlib import Path

from reidmot.online.appearance import AppearanceSettings
from reidmot.online.run import RunSettings
from reidmot.study.grid import format_markdown, run_grid, strategy_memory_grid
from reidmot.tracking.config import get_preset


def simulate_sequences(root: Path, scenario: str, frames: int, seeds, images=True, lidar=False) -> Path:
    from reidmot.sim import simulate

    for i, seed in enumerate(seeds):
        simulate(scenario, frames, seed, root, seq_name=f"{i:04d}", images=images, lidar=lidar, progress=True)
    return root


def train_reid_on_simulator(out: Path, scenario: str, frames: int, seeds, model: str = "resnet18",
                            embedding_dim: int = 128, epochs: int = 6, input_size=(128, 64)) -> str:
    """Simulate training sequences, export crops, train; returns the best checkpoint path."""
    from reidmot.reid.training import TrainConfig, train
    from reidmot.sim import export_reid_crops

    sim_root = simulate_sequences(out / "train_sim", scenario, frames, seeds, images=True)
    crops = out / "train_crops"
    export_reid_crops(sim_root, crops, test_fraction=0.2)
    cfg = TrainConfig.from_preset("strong_baseline", data=str(crops), out_dir=str(out / "reid"), model=model,
                                  embedding_dim=embedding_dim, epochs=epochs, input_size=input_size,
                                  warmup_epochs=1, batch_size=32, device="cpu", progress=True)
    res = train(cfg)
    return res.get("best") or res["last"]


def run_simulated_study(out, scenario: str = "long_occlusion", frames: int = 150, test_seeds=(100, 101),
                        train_seeds=(200, 201, 202), reid_model: str = "resnet18", reid_weights: str | None = None,
                        embedding_dim: int = 128, epochs: int = 6, memories=("cma", "ema", "window"),
                        windows=(1, 10, 50), preset: str = "paper", allow_untrained: bool = False,
                        log=print) -> list[dict]:
    out = Path(out)
    if reid_weights is not None:  # refuse an untrained network before simulating anything
        from reidmot.reid.weights import check_trained

        check_trained(reid_model, reid_weights, allow_untrained, warn=log)
    if reid_weights is None and reid_model != "color_histogram":
        log(f"[1/3] training {reid_model} (d={embedding_dim}) on simulated crops (seeds {list(train_seeds)})")
        reid_weights = train_reid_on_simulator(out, scenario, frames, train_seeds, reid_model, embedding_dim, epochs)
    log(f"[2/3] simulating test sequences (seeds {list(test_seeds)})")
    test_root = simulate_sequences(out / "test_sim", scenario, frames, test_seeds, images=True)
    if reid_model != "color_histogram":
        from reidmot.sim import export_reid_crops

        # every test identity as query/gallery: held-out ReID evaluation (`reidmot reid eval --data …/test_crops`)
        export_reid_crops(test_root, out / "test_crops", test_fraction=0.99)
    settings = RunSettings(kitti_root=str(test_root), detections=str(test_root / "detections"),
                           split=str(test_root / "evaluate_tracking.seqmap.sim"))
    app = AppearanceSettings(model=reid_model, weights=reid_weights, cache_dir=str(out / "embed-cache"),
                             allow_untrained=allow_untrained)
    base = get_preset(preset)
    rows = strategy_memory_grid(base, memories=memories, windows=windows)
    log(f"[3/3] running {len(rows)} tracker configurations")
    results = run_grid(rows, settings, out / "grid", app, log=log)
    log(format_markdown(results, title=f"{scenario}: {len(test_seeds)} sequences × {frames} frames, "
                                      f"ReID {reid_model} ({reid_weights}), base preset {preset}"))
    return results
