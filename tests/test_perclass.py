"""Per-class tracking (issue 15): per-class settings, the multi-class tracker, presets, multi-class evaluation."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from reidmot.cli import main
from reidmot.commands.tracking import config_from_args, describe_config, split_class_key
from reidmot.data.calibration import write_calibration
from reidmot.data.detections import (
    Detections3D,
    detection_folders,
    merge_sequence_detections,
    read_detections,
    write_ab3dmot_detections,
)
from reidmot.geometry.boxes import boxes_to_kitti_hwlxyzr
from reidmot.geometry.frames import Calibration
from reidmot.geometry.projection import project_boxes_to_image
from reidmot.tracking import MultiClassTracker, Tracker, TrackerConfig, build_tracker, get_preset

P2 = np.array([[721.5377, 0.0, 609.5593, 44.85728], [0.0, 721.5377, 172.854, 0.2163791], [0.0, 0.0, 1.0, 0.002745884]])
SIZES = {"Car": (3.9, 1.6, 1.5), "Pedestrian": (0.8, 0.6, 1.75), "Cyclist": (1.8, 0.6, 1.7)}


# ---------------------------------------------------------------------------------------------- configuration
def test_for_class_merges_overrides_and_resolves_appearance():
    cfg = TrackerConfig(max_age=10, min_hits=5, per_class={"Car": {"max_age": 2}, "Cyclist": {"appearance": True}})
    car, ped, cyc, van = (cfg.for_class(c) for c in ("Car", "Pedestrian", "Cyclist", "Van"))
    assert (car.max_age, car.min_hits) == (2, 5)
    assert (ped.max_age, van.max_age) == (10, 10)
    assert car.per_class == {} and ped.per_class == {}
    # the ReID branch is person ReID: appearance None -> on for Pedestrian only; Cyclist forced on here
    assert (car.appearance, ped.appearance, cyc.appearance, van.appearance) == (False, True, True, False)
    assert cfg.for_class(None) is cfg
    assert cfg.classes == ("Car", "Cyclist")


def test_per_class_errors_name_the_class_and_field():
    with pytest.raises(ValueError, match=r"per_class\[Car\].*unknown.*max_agee"):
        TrackerConfig(per_class={"Car": {"max_agee": 2}})
    with pytest.raises(ValueError, match=r"per_class\[Car\].*max_age must be >= 1"):
        TrackerConfig(per_class={"Car": {"max_age": 0}})
    with pytest.raises(ValueError, match=r"per_class\[Car\].*matcher"):
        TrackerConfig(per_class={"Car": {"matcher": "auction"}})
    with pytest.raises(ValueError, match=r"per_class\[Car\].*unknown.*per_class"):
        TrackerConfig(per_class={"Car": {"per_class": {}}})
    with pytest.raises(ValueError, match="mapping"):
        TrackerConfig(per_class={"Car": 2})


def test_yaml_round_trip_keeps_per_class():
    cfg = get_preset("ab3dmot_filtered").with_class_override("Car", max_age=7)
    text = cfg.to_yaml()
    assert yaml.safe_load(text)["per_class"]["Car"]["max_age"] == 7
    back = TrackerConfig.from_yaml(text)
    assert back == cfg and back.per_class == cfg.per_class
    assert back.for_class("Car") == cfg.for_class("Car")
    assert back != cfg.with_class_override("Car", max_age=8)  # per_class takes part in equality
    hash(cfg)  # still hashable (per_class excluded from the hash)


def _args(**kw):
    base = dict(config=None, preset="ab3dmot", set=None, assoc=None, memory=None, window=None, ema_alpha=None,
                wsum_weight=None, emb_threshold=None, ego_motion=False)
    base.update(kw)
    return argparse.Namespace(**base)


def test_set_with_a_class_prefix_overrides_one_class():
    assert split_class_key("Car.max_age") == ("Car", "max_age")
    assert split_class_key(" max_age ") == (None, "max_age")
    with pytest.raises(ValueError, match="Class.field"):
        split_class_key(".max_age")
    cfg = config_from_args(_args(set=["Car.max_age=5", "min_hits=2", "Cyclist.appearance=true", "Car.matcher=greedy"]))
    assert cfg.for_class("Car").max_age == 5 and cfg.for_class("Car").matcher == "greedy"
    assert cfg.for_class("Car").geometry_threshold == -0.2  # the preset's other Car settings stay
    assert cfg.for_class("Pedestrian").max_age == 4 and cfg.min_hits == 2
    assert cfg.for_class("Cyclist").appearance is True
    with pytest.raises(ValueError, match=r"per_class\[Car\].*unknown"):
        config_from_args(_args(set=["Car.nope=1"]))
    text = describe_config(cfg, ("Car", "Pedestrian"))
    assert "class Car: " in text and "max_age=5" in text and "class Pedestrian: " in text


def test_config_yaml_of_a_run_stores_per_class(tmp_path):
    root, det = _multi_dataset(tmp_path / "kitti")
    out = tmp_path / "res"
    rc = main(["track", "--kitti-root", str(root), "--detections", str(det), "--split", "0000", "--preset",
               "ab3dmot", "--classes", "Car,Pedestrian,Cyclist", "--set", "Car.max_age=3", "--out", str(out),
               "--no-progress"])
    assert rc == 0
    stored = yaml.safe_load((out / "config.yaml").read_text())
    cfg = TrackerConfig.from_dict(stored["tracker"])
    assert cfg.for_class("Car").max_age == 3 and cfg.for_class("Cyclist").geometry_metric == "dist_3d"
    assert stored["run"]["classes"] == ["Car", "Pedestrian", "Cyclist"]


# ---------------------------------------------------------------------------------------------- presets
def test_ab3dmot_presets_hold_ab3dmot_kitti_pointrcnn_table():
    """AB3DMOT_libs/model.py get_param (KITTI, det_name 'pointrcnn') and AB3DMOT_libs/utils.py get_threshold."""
    table = {  # (matcher, metric, threshold, min_hits, max_age); Cyclist: dist 2 m, negated as an affinity
        "Car": ("hungarian", "giou_3d", -0.2, 3, 2),
        "Pedestrian": ("greedy", "giou_3d", -0.4, 1, 4),
        "Cyclist": ("hungarian", "dist_3d", -2.0, 3, 4),
    }
    post = {"Car": 3.240738, "Pedestrian": 2.683133, "Cyclist": 3.645319}
    for name in ("ab3dmot", "ab3dmot_filtered"):
        preset = get_preset(name)
        for cls, row in table.items():
            c = preset.for_class(cls)
            assert (c.matcher, c.geometry_metric, c.geometry_threshold, c.min_hits, c.max_age) == row, (name, cls)
            assert c.association == "giou" and c.box2d_source == "detection" and c.output_initial_frames
            assert c.post_min_mean_score == (post[cls] if name == "ab3dmot_filtered" else None)
    # the base settings stay the Pedestrian row: a single-class pedestrian run is today's run
    base = get_preset("ab3dmot")
    assert (base.matcher, base.geometry_threshold, base.min_hits, base.max_age) == ("greedy", -0.4, 1, 4)
    # derived presets do not inherit the table
    assert get_preset("paper").per_class == {} and get_preset("paper_2_step").per_class == {}


def test_default_preset_per_class_settings_are_the_train_selection():
    """scripts/select_per_class_default.py on KITTI train: no grid row beat the base settings with a paired 95 %
    interval above zero, so Car and Cyclist keep default's base association and life cycle, appearance off."""
    d = get_preset("default")
    ped = d.for_class("Pedestrian")
    assert (ped.matcher, ped.geometry_threshold, ped.min_hits, ped.max_age, ped.output_min_score) == (
        "hungarian", 0.0, 3, 10, 2.0)
    assert ped.appearance is True and ped.ego_motion and ped.box2d_source == "detection_or_projection"
    assert d.per_class == {"Car": {"appearance": False}, "Cyclist": {"appearance": False}}
    for cls in ("Car", "Cyclist"):
        c = d.for_class(cls)
        assert c == ped.replace(appearance=False), cls
    # appearance stays off for cars even when the base is switched on
    assert d.replace(appearance=True, association="two_step").for_class("Car").uses_appearance is False


# ---------------------------------------------------------------------------------------------- tracker
def _det(label, boxes, emb=None, scores=None):
    boxes = np.asarray(boxes, dtype=float)
    return Detections3D(boxes, scores=scores, labels=[label] * len(boxes), embeddings=emb)


def _cat(*dets):
    return Detections3D(
        np.concatenate([d.boxes for d in dets]), scores=np.concatenate([d.scores for d in dets]),
        labels=np.concatenate([d.labels for d in dets]),
        embeddings=None if dets[0].embeddings is None else np.concatenate([d.embeddings for d in dets]),
    )


def _box(x, z, cls):
    l, w, h = SIZES[cls]
    return [x, 1.6, z, 0.0, l, w, h]


def test_build_tracker_single_class_is_a_plain_tracker_with_that_class_settings():
    cfg = get_preset("ab3dmot")
    t = build_tracker(cfg, ("Car",))
    assert type(t) is Tracker and t.config == cfg.for_class("Car") and t.config.max_age == 2
    assert type(build_tracker(cfg)) is Tracker and build_tracker(cfg).config is cfg
    m = build_tracker(cfg, ("Car", "Pedestrian"))
    assert isinstance(m, MultiClassTracker)
    assert m.trackers["Car"].config == cfg.for_class("Car")
    assert m.trackers["Pedestrian"].config == cfg.for_class("Pedestrian")


def test_multi_class_tracker_equals_one_tracker_per_class_with_unique_ids():
    """A car and a pedestrian at the same place never meet; each class's tracks are exactly those of its own
    Tracker; IDs are unique across classes."""
    cfg = get_preset("ab3dmot")
    rng = np.random.default_rng(0)
    multi = build_tracker(cfg, ("Car", "Pedestrian", "Cyclist"))
    single = {c: Tracker(cfg.for_class(c)) for c in ("Car", "Pedestrian", "Cyclist")}
    seen: dict[int, tuple] = {}
    for f in range(25):
        frame = {
            "Car": _det("Car", [_box(0.0 + 0.3 * f, 15.0, "Car"), _box(5.0, 30.0 - 0.2 * f, "Car")],
                        scores=rng.uniform(1, 5, 2)),
            "Pedestrian": _det("Pedestrian", [_box(0.0 + 0.3 * f, 15.0, "Pedestrian")], scores=rng.uniform(1, 5, 1)),
            "Cyclist": _det("Cyclist", [_box(-3.0, 10.0 + 0.4 * f, "Cyclist")], scores=rng.uniform(1, 5, 1)),
        }
        if f % 7 == 3:  # a frame without cars: the car tracker still ages its tracks
            frame["Car"] = _det("Car", np.zeros((0, 7)))
        out = multi.update(_cat(*frame.values()))
        expect = {c: single[c].update(frame[c]) for c in frame}
        for c in frame:
            got = [t for t in out if t.label == c]
            assert len(got) == len(expect[c]), (f, c)
            for g, e in zip(got, expect[c], strict=True):
                np.testing.assert_array_equal(g.box, e.box)
                key = (c, e.track_id)
                assert seen.setdefault(g.track_id, key) == key  # one output ID per (class, per-class ID)
        ids = [t.track_id for t in out]
        assert len(ids) == len(set(ids))
    assert len({k[0] for k in seen.values()}) == 3
    assert multi.num_tracks == sum(len(t) for t in single.values())
    assert set(multi.stage_seconds) == set(single["Car"].stage_seconds)


def test_multi_class_tracker_rejects_an_untracked_label():
    m = build_tracker(get_preset("ab3dmot"), ("Car", "Pedestrian"))
    with pytest.raises(ValueError, match="Van.*not among the tracked classes Car, Pedestrian"):
        m.update(_det("Van", [_box(0, 10, "Car")]))


def _swap_scenario(label, cfg, classes):
    """Two objects 4 m apart; on frame 2 the embeddings of the two detections are swapped. Appearance-only
    association (``emb``) then swaps the identities; geometry keeps them. Returns the ID at x≈0 per frame."""
    tracker = build_tracker(cfg, classes)
    e = np.eye(4, dtype=np.float32)[:2]
    boxes = [_box(0.0, 15.0, label), _box(4.0, 15.0, label)]
    ids = []
    for f in range(3):
        emb = e if f < 2 else e[::-1]
        out = tracker.update(_det(label, boxes, emb=emb))
        ids.append(next(t.track_id for t in out if t.box[0] < 2.0))
    return ids


def test_person_embeddings_never_enter_car_association():
    cfg = get_preset("paper").replace(association="emb", min_hits=0, emb_threshold=0.5)
    classes = ("Car", "Pedestrian")
    ped = _swap_scenario("Pedestrian", cfg, classes)
    assert ped[2] != ped[1]  # the scenario is sensitive: for pedestrians, appearance swaps the identity
    car = _swap_scenario("Car", cfg, classes)
    assert car[0] == car[1] == car[2]  # for cars the embeddings are dropped: geometry decides
    assert _swap_scenario("Car", cfg, ("Car",))[2] == _swap_scenario("Car", cfg, ("Car",))[1]  # single class too
    # the same holds inside the multi-class tracker: the car tracker holds no appearance memory at all
    m = build_tracker(cfg, classes)
    m.update(_cat(_det("Car", [_box(0, 15, "Car")], emb=np.eye(4, dtype=np.float32)[:1]),
                  _det("Pedestrian", [_box(9, 15, "Pedestrian")], emb=np.eye(4, dtype=np.float32)[1:2])))
    assert len(m.trackers["Car"].memory) == 0 and len(m.trackers["Pedestrian"].memory) == 1
    # per-class on/off: forcing appearance on for cars makes them use it
    on = cfg.with_class_override("Car", appearance=True)
    forced = _swap_scenario("Car", on, classes)
    assert forced[2] != forced[1]


# ---------------------------------------------------------------------------------------------- data layout
def _multi_dataset(root, seq="0000", frames=30, seed=1):
    """Labels, calib and per-class detection folders (det/pointrcnn_<Class>/) for 2 cars, 2 pedestrians, 1 cyclist."""
    rng = np.random.default_rng(seed)
    split = root / "training"
    write_calibration(split / "calib" / f"{seq}.txt", Calibration(P2=P2))
    # (detected class, ground-truth class, x0, z0, vx, vz): a Van and a sitting Person are KITTI's distractors,
    # detected as Car / Pedestrian
    objs = [("Car", "Car", -4.0, 20.0, 0.3, 0.0), ("Car", "Car", 4.0, 35.0, 0.0, -0.3),
            ("Car", "Van", -8.0, 28.0, 0.0, 0.0), ("Pedestrian", "Pedestrian", -2.0, 10.0, 0.05, 0.0),
            ("Pedestrian", "Pedestrian", 2.5, 12.0, -0.04, 0.02), ("Pedestrian", "Person", 6.0, 14.0, 0.0, 0.0),
            ("Cyclist", "Cyclist", 1.0, 18.0, 0.0, 0.2)]
    lines = []
    rows: dict[str, dict[int, list]] = {c: {} for c in SIZES}
    for f in range(frames):
        for i, (cls, gt_cls, x0, z0, vx, vz) in enumerate(objs):
            box = np.array([_box(x0 + f * vx, z0 + f * vz, cls)])
            b2, valid = project_boxes_to_image(box, P2, (1242, 375))
            if not valid[0]:
                continue
            h, w, l, x, y, z, ry = boxes_to_kitti_hwlxyzr(box)[0]
            lines.append(f"{f} {i} {gt_cls} 0 0 0.0 {b2[0, 0]:.2f} {b2[0, 1]:.2f} {b2[0, 2]:.2f} {b2[0, 3]:.2f} "
                         f"{h:.3f} {w:.3f} {l:.3f} {x:.3f} {y:.3f} {z:.3f} {ry:.3f}")
            if rng.random() < 0.1:
                continue
            noisy = box[0].copy()
            noisy[[0, 2]] += rng.normal(0, 0.05, 2)
            rows[cls].setdefault(f, []).append((noisy, rng.uniform(4, 8), b2[0]))
    (split / "label_02").mkdir(parents=True, exist_ok=True)
    (split / "label_02" / f"{seq}.txt").write_text("\n".join(lines) + "\n")
    det_root = root / "det"
    for cls, per_frame in rows.items():
        frames_ = {f: Detections3D(np.array([r[0] for r in rs]), scores=np.array([r[1] for r in rs]),
                                   labels=[cls] * len(rs), boxes2d=np.array([r[2] for r in rs]),
                                   alphas=np.zeros(len(rs))) for f, rs in per_frame.items()}
        write_ab3dmot_detections(det_root / f"pointrcnn_{cls}" / f"{seq}.txt", frames_)
    return root, det_root


def test_detection_folders_per_class_layouts(tmp_path):
    root, det = _multi_dataset(tmp_path / "kitti")
    classes = ("Car", "Pedestrian", "Cyclist")
    by_parent = detection_folders(det, classes)
    assert by_parent == {det / f"pointrcnn_{c}": (c,) for c in classes}
    listed = ",".join(f"{c}={det / f'pointrcnn_{c}'}" for c in classes)
    assert detection_folders(listed, classes) == by_parent
    by_suffix = ",".join(str(det / f"pointrcnn_{c}") for c in classes)
    assert detection_folders(by_suffix, classes) == by_parent
    plain = det / "pointrcnn_Car"
    assert detection_folders(plain, ("Car", "Pedestrian")) == {plain: ("Car", "Pedestrian")}  # today's layout
    with pytest.raises(FileNotFoundError, match=r"\*_Van"):
        detection_folders(det, ("Car", "Van"))
    with pytest.raises(ValueError, match="no folder for class.*Cyclist"):
        detection_folders(f"Car={plain}", ("Car", "Cyclist"))
    with pytest.raises(ValueError, match="not among the tracked classes"):
        detection_folders(f"Van={plain}", ("Car",))
    with pytest.raises(FileNotFoundError, match="nowhere"):
        detection_folders(f"Car={tmp_path / 'nowhere'}", ("Car",))
    parts = [read_detections(d / "0000.txt", classes=c) for d, c in by_parent.items()]
    merged = merge_sequence_detections(parts)
    assert len(merged) == sum(len(p) for p in parts)
    for f in (0, 5, 17):
        assert sorted(merged[f].labels.tolist()) == sorted(sum((p[f].labels.tolist() for p in parts), []))
        np.testing.assert_array_equal(merged[f].boxes, np.concatenate([p[f].boxes for p in parts]))


def test_run_several_classes_evaluates_each_and_names_the_evaluator(tmp_path, capsys):
    from reidmot.eval.kitti import evaluate_kitti

    root, det = _multi_dataset(tmp_path / "kitti")
    out = tmp_path / "res"
    rc = main(["run", "--kitti-root", str(root), "--detections", str(det), "--split", "0000", "--preset", "ab3dmot",
               "--classes", "Car,Pedestrian,Cyclist", "--out", str(out), "--no-progress"])
    assert rc == 0
    text = capsys.readouterr().out
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics) == {"car", "pedestrian", "cyclist"}
    for cls in metrics:
        assert metrics[cls]["COMBINED"]["HOTA"] > 60, cls
        assert (out / f"metrics_{cls}.csv").read_text().startswith("sequence,HOTA")
    evaluators = json.loads((out / "evaluators.json").read_text())
    assert "Kitti2DBox (official class)" in evaluators["car"] and "official" in evaluators["pedestrian"]
    assert "extended by reidmot" in evaluators["cyclist"] and evaluators["cyclist"] in text
    # output IDs are unique across classes
    rows = [line.split() for line in (out / "data" / "0000.txt").read_text().splitlines()]
    owner: dict[str, str] = {}
    assert all(owner.setdefault(r[1], r[2]) == r[2] for r in rows)
    assert {r[2] for r in rows} == {"Car", "Pedestrian", "Cyclist"}
    # cross-check of the extension's route: car and pedestrian through it (with their official distractors)
    # give exactly the official numbers, the Van- and Person-distractor tracks included
    labels = root / "training" / "label_02"
    official = evaluate_kitti(out / "data", labels, {"0000": 30}, classes=("car", "pedestrian"))
    routed = evaluate_kitti(out / "data", labels, {"0000": 30}, classes=("car", "pedestrian"), route_extended=True)
    assert routed == official
    assert official["car"]["COMBINED"] == metrics["car"]["COMBINED"]
    # the route is sensitive to the distractor: without Van as the car distractor the van track is a false positive
    from reidmot.eval import kitti as ek

    saved = ek._OFFICIAL_RULES["car"]
    try:
        ek._OFFICIAL_RULES["car"] = ("car", ())
        no_van = evaluate_kitti(out / "data", labels, {"0000": 30}, classes=("car",), route_extended=True)
    finally:
        ek._OFFICIAL_RULES["car"] = saved
    assert no_van["car"]["COMBINED"]["DetA"] < official["car"]["COMBINED"]["DetA"]
    # eval alone picks the tracked classes up from config.yaml
    rc = main(["eval", "--results", str(out), "--kitti-root", str(root), "--split", "0000"])
    assert rc == 0 and set(json.loads((out / "metrics.json").read_text())) == {"car", "pedestrian", "cyclist"}
    with pytest.raises(ValueError, match="cannot evaluate class.*van"):
        evaluate_kitti(out / "data", labels, {"0000": 30}, classes=("van",))


def test_offline_mean_score_filter_uses_each_class_threshold():
    from reidmot.data.results import ResultRow
    from reidmot.online.run import _post_filter

    def row(tid, label, score):
        return ResultRow(0, tid, label, 0.0, np.zeros(4), np.array(_box(0, 10, label)), score)

    rows = [row(1, "Car", 3.0), row(1, "Car", 3.4), row(2, "Car", 3.3), row(3, "Pedestrian", 2.7),
            row(4, "Pedestrian", 2.6), row(5, "Cyclist", 3.7), row(6, "Cyclist", 3.5)]
    cfg = get_preset("ab3dmot_filtered")  # Car 3.240738, Pedestrian 2.683133, Cyclist 3.645319
    kept = _post_filter(rows, cfg, ("Car", "Pedestrian", "Cyclist"))
    assert [(r.track_id, r.score) for r in kept] == [(2, 3.3), (3, 2.7), (5, 3.7)]
    assert [r.track_id for r in _post_filter(rows[:3], cfg, ("Car",))] == [2]  # one class: its own threshold
    assert _post_filter(rows, get_preset("ab3dmot"), ("Car", "Pedestrian", "Cyclist")) == rows


def test_a_class_without_any_detection_is_warned_once(tmp_path, capsys):
    root, det = _multi_dataset(tmp_path / "kitti")
    out = tmp_path / "res"
    main(["track", "--kitti-root", str(root), "--detections", str(det / "pointrcnn_Pedestrian"), "--split", "0000",
          "--classes", "Car,Pedestrian", "--preset", "ab3dmot", "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err
    assert err.count("class Car: no detections") == 1
    assert "Pedestrian: no detections" not in err


_NAMES = st.text(st.sampled_from("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ_0123456789"), min_size=1, max_size=12)
_OVERRIDES = st.fixed_dictionaries({}, optional={
    "max_age": st.integers(1, 50), "min_hits": st.integers(0, 20), "matcher": st.sampled_from(["greedy", "hungarian"]),
    "geometry_threshold": st.floats(-1, 1, allow_nan=False), "appearance": st.sampled_from([None, True, False]),
    "output_min_score": st.one_of(st.none(), st.floats(-5, 10, allow_nan=False)),
})


@settings(max_examples=60, deadline=None)
@given(cls=_NAMES, field=_NAMES)
def test_split_class_key_property(cls, field):
    assert split_class_key(f"{cls}.{field}") == (cls, field)
    assert split_class_key(field) == (None, field)


@settings(max_examples=60, deadline=None)
@given(per_class=st.dictionaries(_NAMES, _OVERRIDES, max_size=4), base_age=st.integers(1, 30))
def test_per_class_yaml_round_trip_and_resolution_property(per_class, base_age):
    cfg = TrackerConfig(max_age=base_age, per_class=per_class)
    back = TrackerConfig.from_yaml(cfg.to_yaml())
    assert back == cfg
    for cls, ov in per_class.items():
        c = back.for_class(cls)
        assert c.max_age == ov.get("max_age", base_age) and c.per_class == {}
        for k, v in ov.items():
            if k != "appearance" or v is not None:
                assert getattr(c, k) == v, (cls, k)
        assert c.appearance in (True, False)


def test_a_base_field_change_reaches_pedestrians_under_the_ab3dmot_presets():
    """Review fix: the presets carried a Pedestrian entry equal to the base fields, so ``--preset ab3dmot --set
    max_age=8`` (or ``reidmot tune`` of any of those fields) silently left pedestrians at max_age 4."""
    for name in ("ab3dmot", "ab3dmot_filtered"):
        cfg = get_preset(name).replace(max_age=8, min_hits=2, matcher="hungarian", post_min_mean_score=None)
        ped = cfg.for_class("Pedestrian")
        assert (ped.max_age, ped.min_hits, ped.matcher, ped.post_min_mean_score) == (8, 2, "hungarian", None), name
        assert cfg.for_class("Car").max_age == 2 and cfg.for_class("Cyclist").min_hits == 3  # their own rows
