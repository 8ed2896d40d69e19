"""Appearance you can trust (issue 10, ReID side): untrained networks refused, safe weight loading, --dim honesty,
ONNX metadata, threads, chunked embedding, calibrated thresholds and ``emb_threshold: auto``."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest
from helpers_synth import make_dataset
from test_appearance_pipeline import paint_images

from reidmot.cli import main

torch = pytest.importorskip("torch")
pytest.importorskip("onnxruntime")

from reidmot.reid import build_embedder, build_model  # noqa: E402
from reidmot.reid.embedder import OnnxEmbedder, TorchEmbedder  # noqa: E402
from reidmot.reid.export import export_onnx  # noqa: E402
from reidmot.reid.weights import load_weights, untrained_reason  # noqa: E402


def _crops(n=5, seed=0):
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, (int(rng.integers(20, 90)), int(rng.integers(10, 45)), 3), dtype=np.uint8)
            for _ in range(n)]


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("trust_ds")
    root, det = make_dataset(tmp / "kitti", frames=8, people=2, seed=3, miss=0.0)
    paint_images(root, frames=8)
    return root, det


# ------------------------------------------------------------------ 1. untrained networks are refused
@pytest.mark.parametrize("model", ["resnet18", "mobilenet_v2", "mgn", "vit_b_16", "osnet_x0_25"])
def test_zoo_model_without_weights_is_untrained(model):
    reason = untrained_reason(model, None)
    assert reason is not None and model in reason
    assert untrained_reason("color_histogram") is None


def test_cli_run_refuses_untrained_model_unless_allowed(small_dataset, tmp_path, capsys):
    root, det = small_dataset
    args = ["run", "--kitti-root", str(root), "--detections", str(det), "--split", "0000", "--preset", "paper",
            "--assoc", "two_step", "--reid-model", "mobilenet_v3_small", "--reid-dim", "128", "--no-progress"]
    assert main(args + ["--out", str(tmp_path / "refused")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "untrained appearance model" in err and "mobilenet_v3_small" in err
    assert not (tmp_path / "refused" / "data").exists()  # refused before any work
    assert main(args + ["--out", str(tmp_path / "timing"), "--allow-untrained", "--reid-threads", "1"]) == 0
    cap = capsys.readouterr()
    # one warning line through the project's logger (stderr), not a print on stdout
    assert "warning: untrained appearance model allowed" in cap.err and "model allowed" not in cap.out
    assert (tmp_path / "timing" / "data" / "0000.txt").is_file()


def test_untrained_export_is_marked_and_refused(tmp_path):
    from reidmot.reid.models import load_model

    path = export_onnx(load_model("osnet_x0_25", embedding_dim=64, input_size=(64, 32)), tmp_path / "rand.onnx")
    assert "untrained" in (untrained_reason(str(path)) or "") or "no weights" in (untrained_reason(str(path)) or "")
    from reidmot.online.appearance import AppearanceSettings, appearance_hook_factory

    with pytest.raises(ValueError, match="untrained appearance model"):
        appearance_hook_factory(AppearanceSettings(model=str(path)))
    appearance_hook_factory(AppearanceSettings(model=str(path), allow_untrained=True), log=lambda s: None)


def test_trained_checkpoints_are_accepted(shared_data, tmp_path):
    osnet = shared_data / "reid" / "weights" / "osnet_x0_25_market1501.pt"
    assert untrained_reason("osnet_x0_25", str(osnet)) is None
    model = build_model("resnet18", embedding_dim=32, input_size=(32, 16))
    ck = tmp_path / "ck.pt"
    torch.save({"model_config": model.config.to_dict(), "model": model.state_dict()}, ck)
    assert untrained_reason(str(ck)) is None and untrained_reason("resnet18", str(ck)) is None
    torch.save(model.backbone.state_dict(), tmp_path / "backbone.pt")
    assert "backbone-only" in untrained_reason("resnet18", str(tmp_path / "backbone.pt"))


# ------------------------------------------------------------------ 3. weights are read safely
class _Evil:
    def __reduce__(self):
        return (print, ("code ran",))


def test_weights_errors_name_the_file_and_never_unpickle_code(tmp_path, shared_data, capsys):
    from reidmot.reid.osnet import build_osnet, load_torchreid_osnet

    good = (shared_data / "reid" / "weights" / "osnet_x0_25_market1501.pt").read_bytes()
    trunc = tmp_path / "trunc.pt"
    trunc.write_bytes(good[: len(good) // 3])
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint" * 10)
    evil = tmp_path / "evil.pt"
    torch.save({"conv1.conv.weight": torch.zeros(1), "x": _Evil()}, evil)
    for path in (trunc, garbage):
        with pytest.raises(ValueError, match=f"{path.name}: corrupt or truncated"):
            load_weights(path)
        with pytest.raises(ValueError, match=path.name):
            load_torchreid_osnet(build_osnet("osnet_x0_25"), path)
    with pytest.raises(ValueError, match="evil.pt: refused.*execute code"):
        load_torchreid_osnet(build_osnet("osnet_x0_25"), evil)
    assert "code ran" not in capsys.readouterr().out
    with pytest.raises(FileNotFoundError, match="missing.pt"):
        load_weights(tmp_path / "missing.pt")
    # the CLI: one line, exit 2
    assert main(["reid", "export", "--model", "osnet_x0_25", "--weights", str(trunc), "--onnx",
                 str(tmp_path / "x.onnx")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "trunc.pt" in err
    assert isinstance(pickle.UnpicklingError, type)  # (the error class the loader maps)


# ------------------------------------------------------------------ 4. --dim, ONNX metadata, .onnx paths
def test_dim_with_torchreid_osnet_is_refused(shared_data, tmp_path, capsys):
    w = str(shared_data / "reid" / "weights" / "osnet_x0_25_market1501.pt")
    with pytest.raises(ValueError, match="512-d feature.*--dim 128"):
        build_embedder("osnet_x0_25", weights=w, embedding_dim=128, backend="torch")
    assert build_embedder("osnet_x0_25", weights=w, embedding_dim=512, backend="torch").embedding_dim == 512
    assert main(["reid", "export", "--model", "osnet_x0_25", "--weights", w, "--dim", "128", "--onnx",
                 str(tmp_path / "m.onnx")]) == 2
    assert "--dim 128" in capsys.readouterr().err and not (tmp_path / "m.onnx").exists()


def test_dim_contradicting_a_checkpoint_is_refused(tmp_path):
    model = build_model("resnet18", embedding_dim=32, input_size=(32, 16))
    ck = tmp_path / "ck.pt"
    torch.save({"model_config": model.config.to_dict(), "model": model.state_dict()}, ck)
    with pytest.raises(ValueError, match="d=32"):
        build_embedder(str(ck), embedding_dim=128, backend="torch")
    assert build_embedder(str(ck), backend="torch").embedding_dim == 32


def _bn_model():
    torch.manual_seed(0)
    model = build_model("osnet_x0_25", embedding_dim=64, input_size=(64, 32))
    model.train()
    with torch.no_grad():
        model(torch.randn(8, 3, 64, 32))
    return model.eval()


def test_onnx_embedder_uses_metadata_mean_std(tmp_path):
    import onnx

    model = _bn_model()
    path = export_onnx(model, tmp_path / "m.onnx")
    proto = onnx.load(str(path))
    mean, std = [0.5, 0.5, 0.5], [0.25, 0.3, 0.35]
    for p in proto.metadata_props:
        if p.key == "reidmot.mean":
            p.value = json.dumps(mean)
        if p.key == "reidmot.std":
            p.value = json.dumps(std)
    other = tmp_path / "other_norm.onnx"
    onnx.save(proto, str(other))
    oe = OnnxEmbedder(other)
    te = TorchEmbedder(model)
    te.mean, te.std = np.array(mean, np.float32), np.array(std, np.float32)
    crops = _crops(4)
    assert np.allclose(oe.mean, mean) and np.allclose(oe.std, std)
    assert np.abs(oe.embed(crops) - te.embed(crops)).max() < 1e-5
    assert np.abs(OnnxEmbedder(path).embed(crops) - oe.embed(crops)).max() > 1e-3  # the metadata matters


# ------------------------------------------------------------------ 7. threads, auto backend, chunks
def test_threads_are_applied_to_torch_and_onnxruntime(shared_data):
    w = str(shared_data / "reid" / "weights" / "osnet_x0_25_market1501.pt")
    before = torch.get_num_threads()
    try:
        te = build_embedder("osnet_x0_25", weights=w, backend="torch", num_threads=2)
        assert torch.get_num_threads() == 2 and te.num_threads == 2
        build_embedder("osnet_x0_25", weights=w, backend="torch")  # default: one thread
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
    oe = build_embedder("osnet_x0_25", weights=w, num_threads=2)
    assert oe.backend == "onnx" and oe.num_threads == 2
    assert oe.session.get_session_options().intra_op_num_threads == 2
    assert build_embedder("osnet_x0_25", weights=w).session.get_session_options().intra_op_num_threads == 1


def test_auto_backend_is_onnxruntime_on_cpu_and_equal_to_torch(shared_data, tmp_path, monkeypatch):
    monkeypatch.setenv("REIDMOT_CACHE_DIR", str(tmp_path / "cache"))
    w = str(shared_data / "reid" / "weights" / "osnet_x0_25_market1501.pt")
    auto = build_embedder("osnet_x0_25", weights=w)
    te = build_embedder("osnet_x0_25", weights=w, backend="torch")
    assert auto.backend == "onnx" and te.backend == "torch"
    cached = list((tmp_path / "cache" / "onnx").glob("osnet_x0_25-*.onnx"))
    assert len(cached) == 1  # exported once, on the fly, and cached
    crops = _crops(6, seed=4)
    assert np.abs(auto.embed(crops) - te.embed(crops)).max() < 1e-5
    again = build_embedder("osnet_x0_25", weights=w)
    assert np.abs(again.embed(crops) - auto.embed(crops)).max() == 0.0


def test_crops_are_preprocessed_and_embedded_in_bounded_chunks(monkeypatch):
    import reidmot.reid.embedder as E

    model = _bn_model()
    te = TorchEmbedder(model, batch_size=3)
    assert TorchEmbedder(model).batch_size == E.DEFAULT_CPU_BATCH == 8
    seen_pre, seen_net = [], []
    real_pre, real_net = E.preprocess_crops, te._embed_batch
    monkeypatch.setattr(E, "preprocess_crops", lambda crops, *a: seen_pre.append(len(crops)) or real_pre(crops, *a))
    monkeypatch.setattr(te, "_embed_batch", lambda x: seen_net.append(len(x)) or real_net(x))
    crops = _crops(8, seed=2)
    out = te.embed(crops)
    assert seen_pre == seen_net == [3, 3, 2]
    whole = TorchEmbedder(model, batch_size=64).embed(crops)
    assert np.abs(out - whole).max() < 1e-5
    bad = crops[:4] + [crops[0][..., :2]]
    with pytest.raises(ValueError, match="crop 4"):
        te.embed(bad)


# ------------------------------------------------------------------ 2. the KITTI-ReID crop cache is keyed on its inputs
def test_kitti_reid_cache_is_keyed_on_its_inputs(kitti_root, tmp_path, capsys, monkeypatch):
    import reidmot.data.kitti_reid as KR
    from reidmot.reid.datasets import load_reid_split

    cache = tmp_path / "kr"
    common = ["reid", "eval", "--model", "color_histogram", "--data", str(kitti_root), "--format", "kitti",
              "--kitti-cache", str(cache), "--quiet"]
    assert main(common + ["--eval-seqs", "0016", "--output", str(tmp_path / "m16.json")]) == 0
    assert json.loads((tmp_path / "m16.json").read_text())["num_queries"] > 0
    built = sorted(cache.glob("kitti-reid-*"))
    assert len(built) == 1
    # the 0016 cache is never used for 0000 (which has no images here): a clear error, no numbers, no empty cache
    assert main(common + ["--eval-seqs", "0000", "--output", str(tmp_path / "m00.json")]) == 2
    err = capsys.readouterr().err
    assert "no pedestrian crops in sequences 0000" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "m00.json").exists()
    assert sorted(cache.glob("kitti-reid-*")) == built and not list(cache.glob(".tmp-*"))
    # the same inputs reuse the cache without cutting crops again; other inputs get their own folder
    calls = []
    monkeypatch.setattr(KR, "build_kitti_reid", lambda *a, **k: calls.append(a) or {"query": 0})
    again = load_reid_split(kitti_root, "kitti", cache_dir=cache, eval_sequences=("0016",), progress=False)
    assert calls == [] and again.query
    k = KR.kitti_reid_cache_key
    assert k(kitti_root, (), ("0016",)) != k(kitti_root, (), ("0000",))
    assert k(kitti_root, (), ("0016",)) != k(kitti_root, ("0016",), ())
    assert k(kitti_root, (), ("0016",)) != k(kitti_root, (), ("0016",), filt=KR.KittiReIDFilter(min_height=40))
    assert k(kitti_root, (), ("0016",)) != k(kitti_root, (), ("0016",), num_pseudo_cams=3)
    assert k(kitti_root, (), ("0016",)) == k(kitti_root, (), ("0016",))


def test_kitti_reid_cache_key_follows_label_and_image_content(tmp_path):
    import shutil

    from reidmot.data.kitti_reid import kitti_reid_cache_key

    root, _ = make_dataset(tmp_path / "kitti", frames=4, people=2, seed=1)
    paint_images(root, frames=4)
    k0 = kitti_reid_cache_key(root, (), ("0000",))
    lab = root / "training" / "label_02" / "0000.txt"
    text = lab.read_text()
    lab.write_text(text + "\n")  # same rows, one byte more: the key follows the bytes, not the parse
    k1 = kitti_reid_cache_key(root, (), ("0000",))
    assert k1 != k0
    img = root / "training" / "image_02" / "0000" / "000001.png"
    shutil.copy(root / "training" / "image_02" / "0000" / "000000.png", img)
    assert kitti_reid_cache_key(root, (), ("0000",)) != k1


# ------------------------------------------------------------------ 5. calibrated thresholds, emb_threshold: auto
def _brute_threshold(diff, f):
    """Smallest candidate t (each value, or just above it) with share(diff >= t) <= f."""
    cands = sorted(set(diff.tolist()) | {float(np.nextafter(v, np.inf)) for v in diff.tolist()})
    return min(t for t in cands + [2.0] if np.mean(diff >= t) <= f)


def test_threshold_for_false_match_rate_matches_brute_force():
    from hypothesis import given, settings
    from hypothesis import strategies as st

    from reidmot.reid.calibration import threshold_for_false_match_rate

    @settings(max_examples=60, deadline=None)
    @given(st.lists(st.floats(-1, 1, width=32), min_size=1, max_size=40), st.floats(0.0, 0.99))
    def check(values, f):
        d = np.array(values, np.float64)
        t = threshold_for_false_match_rate(d, f)
        assert np.mean(d >= t) <= f + 1e-12
        assert t == -1.0 or t == _brute_threshold(d, f)

    check()
    d = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95])
    assert 0.9 < threshold_for_false_match_rate(d, 0.1) <= np.nextafter(0.9, 1)  # one false match allowed: 0.95
    with pytest.raises(ValueError, match="false-match rate"):
        threshold_for_false_match_rate(d, 1.0)


@pytest.fixture(scope="module")
def synth_crops(tmp_path_factory):
    from reidmot.reid.synthetic import write_synthetic_market

    return write_synthetic_market(tmp_path_factory.mktemp("cal_synth"), num_train_ids=3, num_test_ids=3,
                                  images_per_id=4, size=(32, 16))


def test_calibrate_cli_record_plot_and_threshold(synth_crops, tmp_path, capsys):
    from reidmot.data.kitti_reid import read_image_rgb
    from reidmot.data.market1501 import Market1501
    from reidmot.reid.embedder import ColorHistogramEmbedder

    out = tmp_path / "hist.calibration.json"
    assert main(["reid", "calibrate", "--model", "color_histogram", "--data", str(synth_crops)]) == 2
    assert "--output" in capsys.readouterr().err  # no weights file to sit beside
    assert main(["reid", "calibrate", "--model", "color_histogram", "--data", str(synth_crops), "--output", str(out),
                 "--false-match-rate", "0.05", "--quiet"]) == 0
    rec = json.loads(out.read_text())
    png = tmp_path / "hist.calibration.png"
    assert rec["plot"] == str(png) and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # recompute independently: every crop of the folder, ids kept apart, pairs across cameras
    split = Market1501(synth_crops).split()
    samples = [(s.path, s.pid + 1000, s.camid) for s in split.train] + [(s.path, s.pid, s.camid)
                                                                        for s in split.query + split.gallery]
    e = ColorHistogramEmbedder().embed([read_image_rgb(p) for p, _, _ in samples])
    pid = np.array([s[1] for s in samples])
    cam = np.array([s[2] for s in samples])
    S = e.astype(np.float64) @ e.T.astype(np.float64)
    same, diff = [], []
    for i in range(len(samples)):
        for j in range(i + 1, len(samples)):
            if pid[i] != pid[j]:
                diff.append(S[i, j])
            elif cam[i] != cam[j]:
                same.append(S[i, j])
    diff, same = np.array(diff), np.array(same)
    assert rec["diff"]["count"] == len(diff) and rec["same"]["count"] == len(same)
    assert rec["num_identities"] == 6 and rec["false_match_rate"] == 0.05
    assert rec["threshold"] == pytest.approx(_brute_threshold(diff, 0.05), abs=1e-6)
    assert rec["true_match_rate"] == pytest.approx(np.mean(same >= rec["threshold"]), abs=1e-9)
    assert sum(rec["histogram"]["diff"]) == len(diff)
    assert "threshold" in capsys.readouterr().out


def test_calibration_sidecar_is_found_by_the_embedder_and_checked(synth_crops, tmp_path, capsys):
    from reidmot.reid.calibration import load_calibration

    model = build_model("resnet18", embedding_dim=32, input_size=(32, 16))
    ck = tmp_path / "ck.pt"
    torch.save({"model_config": model.config.to_dict(), "model": model.state_dict()}, ck)
    assert build_embedder(str(ck)).calibration is None
    assert main(["reid", "calibrate", "--model", str(ck), "--data", str(synth_crops), "--quiet"]) == 0
    side = tmp_path / "ck.pt.calibration.json"
    rec = json.loads(side.read_text())
    emb = build_embedder(str(ck))
    assert emb.calibrated_threshold == rec["threshold"] and rec["weights"] == str(ck)
    # other weights under the same name: the sidecar is refused, never silently used
    torch.save({"model_config": model.config.to_dict(), "model": build_model("resnet18", 32, input_size=(32, 16))
                .state_dict()}, ck)
    with pytest.raises(ValueError, match="calibrated for other weights"):
        load_calibration(str(ck))
    side.write_text(json.dumps(dict(rec, threshold=3.0, weights_sha256=None)))
    with pytest.raises(ValueError, match="threshold"):
        load_calibration(str(ck))


def test_emb_threshold_auto_config_and_tracker_guard():
    from reidmot.tracking.config import PAPER_TABLE_PRESETS, TrackerConfig, get_preset
    from reidmot.tracking.tracker import Tracker

    cfg = get_preset("paper").replace(association="two_step", emb_threshold="auto")
    assert TrackerConfig.from_yaml(cfg.to_yaml()).emb_threshold == "auto"
    with pytest.raises(ValueError, match="emb_threshold"):
        get_preset("paper").replace(emb_threshold="high")
    with pytest.raises(ValueError, match="emb_threshold"):
        get_preset("paper").replace(emb_threshold=1.5)
    with pytest.raises(ValueError, match="resolve"):
        Tracker(cfg)
    # the paper presets keep the paper's fixed 0.9
    assert get_preset("paper").emb_threshold == 0.9
    assert {p.emb_threshold for p in PAPER_TABLE_PRESETS.values()} == {0.9}


def test_emb_threshold_auto_resolved_from_calibration_in_run(small_dataset, synth_crops, tmp_path, capsys):
    import yaml

    root, det = small_dataset
    cal = tmp_path / "hist.json"
    assert main(["reid", "calibrate", "--model", "color_histogram", "--data", str(synth_crops), "--output", str(cal),
                 "--quiet"]) == 0
    t = json.loads(cal.read_text())["threshold"]
    args = ["run", "--kitti-root", str(root), "--detections", str(det), "--split", "0000", "--preset", "paper",
            "--assoc", "two_step", "--emb-threshold", "auto", "--reid-model", "color_histogram", "--no-progress"]
    assert main(args + ["--out", str(tmp_path / "nocal")]) == 2
    err = capsys.readouterr().err
    assert "'auto' needs a calibrated embedder" in err and len(err.strip().splitlines()) == 1
    assert main(args + ["--out", str(tmp_path / "a"), "--reid-calibration", str(cal)]) == 0
    saved = yaml.safe_load((tmp_path / "a" / "config.yaml").read_text())
    saved = saved.get("tracker", saved)
    assert saved["emb_threshold"] == pytest.approx(t) and t != 0.9
    assert f"emb_threshold auto -> {t:.4f}" in capsys.readouterr().out


# ------------------------------------------------------------------ 6. timing labels: end to end with a detector
def test_end_to_end_time_includes_the_detector(small_dataset, tmp_path):
    import time as _time

    from reidmot.data.detections import read_detections
    from reidmot.online.run import RunSettings, track_run
    from reidmot.study.grid import format_markdown
    from reidmot.tracking.config import get_preset

    root, det = small_dataset

    class SlowDetector:
        def detect_sequence(self, seq, frames):
            _time.sleep(0.08)
            return read_detections(det / f"{seq.name}.txt", classes=("Pedestrian",), max_frame=len(frames) - 1)

    (root / "training" / "velodyne" / "0000").mkdir(parents=True, exist_ok=True)  # the run checks the scans exist
    settings = RunSettings(kitti_root=str(root), detections=None, split="0000")
    t = track_run(settings, get_preset("paper"), tmp_path / "d", detector=SlowDetector(), progress=False)
    per_frame_detect = 1000 * 0.08 / t["frames"]
    assert t["end_to_end_ms_per_frame"] >= t["total_ms_per_frame"] + per_frame_detect - 1e-6
    assert t["ms_per_frame"]["detect"] >= per_frame_detect - 1e-6
    f = track_run(RunSettings(kitti_root=str(root), detections=str(det), split="0000"), get_preset("paper"),
                  tmp_path / "f", progress=False)
    assert f["end_to_end_ms_per_frame"] is None
    row = {"label": "x", "HOTA": 1, "DetA": 1, "AssA": 1, "MOTA": 1, "IDSW": 0, "IDF1": 1, "time_ms": 1}
    assert "tracker + crops + ReID, no detector" in format_markdown([row])


def test_missing_model_or_weights_file_is_named_before_work(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.pt: ReID model file not found"):
        untrained_reason(str(tmp_path / "nope.pt"))
    with pytest.raises(FileNotFoundError, match="w.pt: weights file not found"):
        untrained_reason("resnet18", str(tmp_path / "w.pt"))
