"""The ROS 2 node checked from the outside, as a robotics engineer would: an independent rclpy publisher (default
publishers: reliable, keep last 10) plays a simulated scene at 10 Hz — CameraInfo, bgr8 images and precomputed
detections, written from docs/robot.md alone — to ``reidmot ros2`` running in its own process, and reads the
track table back. Loopback only (localhost discovery, a private domain). Needs the ``ros`` extra.

Phases (each printed with its numbers, all in one JSON with ``--json``):

* ``stream``: every frame answered or counted as dropped by the node (its summary), reply latency p50/p95 (publish
  of the detections → arrival of the track table), IDs and boxes of every answered frame against the offline
  :class:`~reidmot.online.pipeline.Pipeline` on the same frames;
* ``malformed``: a 16UC1 image, an image with a wrong step, a CameraInfo with P all zero, detections with a NaN
  row, bytes that are no message: the node keeps running, logs one line per condition, and the next good frame
  is answered with its image;
* ``gap``: 5 s without messages (stamps jump 5 s): one log line, tracking goes on;
* ``param``: ``max_age`` changed over the parameter service: applied; ``memory``: refused with the reason;
* ``restart``: the player starts again at the first stamp: one reset line, the replay's IDs equal the offline run's;
* ``--sigint-runs K``: K node processes each sent SIGINT (or SIGTERM every fifth) at a random moment — while
  starting, idle, or in the middle of a PointPillars inference (the node driven by LiDAR clouds): exit code, time
  to exit, tracebacks.

    nice -n 10 .venv/bin/python benchmarks/ros_publisher_check.py --frames 60 --reid none
    nice -n 10 .venv/bin/python benchmarks/ros_publisher_check.py --frames 60 --reid osnet_x0_25 --phases stream
    nice -n 10 .venv/bin/python benchmarks/ros_publisher_check.py --phases none --sigint-runs 30
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import random
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
REID_WEIGHTS = {"osnet_x0_25": "reid/weights/osnet_x0_25_market1501.pt"}
PERIOD_NS = 100_000_000
BASE = 1_800_000_000 * 1_000_000_000


def _env(domain: int) -> dict:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               RMW_IMPLEMENTATION="rmw_fastrtps_cpp", PYTHONPATH=str(ROOT / "src"))
    env.pop("ROS_LOCALHOST_ONLY", None)
    return env


def simulate(out: Path, frames: int, scenario: str, lidar: bool) -> None:
    cmd = [sys.executable, "-m", "reidmot.cli", "sim", "--scenario", scenario, "--frames", str(frames), "--out", str(out),
           "--quiet"] + ([] if lidar else ["--no-lidar"])
    subprocess.run(cmd, check=True, capture_output=True, env=_env(0))


class Scene:
    """The simulated sequence as a sensor would give it: calibration, RGB images, detections per frame."""

    def __init__(self, root: Path, frames: int):
        from reidmot.data import read_calibration, read_detections
        from reidmot.data.kitti_reid import read_image_rgb

        self.calib = read_calibration(root / "training" / "calib" / "0000.txt")
        self.dets = read_detections(root / "detections" / "0000.txt")
        self.images = [read_image_rgb(root / "training" / "image_02" / "0000" / f"{f:06d}.png") for f in range(frames)]
        self.size = (self.images[0].shape[1], self.images[0].shape[0])
        self.frames = frames

    def detections(self, f: int):
        from reidmot.data.detections import Detections3D

        d = self.dets[f]
        return Detections3D(d.boxes, scores=d.scores, labels=d.labels, boxes2d=d.boxes2d, alphas=d.alphas)


def offline(scene: Scene, cfg, embedder, frames) -> list[np.ndarray]:
    """Track tables (IDs + boxes) of the offline pipeline on ``frames`` (a fresh pipeline)."""
    from reidmot.online.pipeline import Pipeline, SensorFrame
    from reidmot.ros import messages as M

    pipe = Pipeline(cfg, calib=scene.calib, image_size=scene.size, embedder=embedder, classes=("Pedestrian",),
                    frame_period=0.1)
    out = []
    for k, f in enumerate(frames):
        res = pipe.step(SensorFrame(stamp=(BASE + k * PERIOD_NS) * 1e-9, detections=scene.detections(f),
                                    image=scene.images[f]))
        out.append(M.tracks_to_table(res.tracks, 10.0, None, M.track_covariances(pipe.tracker)))
    return out


class NodeProcess:
    def __init__(self, params: dict, domain: int, log: Path, fastdds: bool = False):
        args = [sys.executable, "-m", "reidmot.cli", "ros2", *(["--fastdds-profile"] if fastdds else []), "--ros-args"]
        for k, v in params.items():
            args += ["-p", f"{k}:={v}"]
        self.log = log
        self._fh = open(log, "w")  # noqa: SIM115
        self.t_start = time.monotonic()
        self.proc = subprocess.Popen(args, stdout=self._fh, stderr=subprocess.STDOUT, env=_env(domain))

    def text(self) -> str:
        return self.log.read_text()

    def wait_for(self, pattern: str, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if re.search(pattern, self.text()):
                return True
            if self.proc.poll() is not None:
                return False
            time.sleep(0.05)
        return False

    def stop(self, sig=signal.SIGINT, timeout: float = 30.0) -> tuple[int | None, float]:
        t0 = time.monotonic()
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            rc = self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            rc = None
        self._fh.close()
        return rc, time.monotonic() - t0


class Player:
    """The independent publisher: default rclpy publishers, one frame per 100 ms of wall time."""

    def __init__(self, ns: str):
        import rclpy
        from sensor_msgs.msg import CameraInfo, Image, PointCloud2

        rclpy.init()
        self.rclpy = rclpy
        self.node = rclpy.create_node("independent_player")
        self.pub_info = self.node.create_publisher(CameraInfo, f"{ns}/camera_info", 10)
        self.pub_img = self.node.create_publisher(Image, f"{ns}/image", 10)
        self.pub_det = self.node.create_publisher(PointCloud2, f"{ns}/detections", 10)
        self.sent: dict[int, float] = {}
        self.got: dict[int, tuple[float, np.ndarray]] = {}
        self.tracks_topic = f"{ns}/tracks"
        self.node.create_subscription(PointCloud2, self.tracks_topic, self._on_tracks, 50, raw=True)

    def _on_tracks(self, raw) -> None:
        from reidmot.ros import messages as M

        msg = M.deserialize(raw, M.POINTCLOUD2)
        cols = M.cloud_fields(msg)
        table = np.column_stack([cols[c] for c in M.TRACK_FIELDS]).reshape(-1, len(M.TRACK_FIELDS))
        self.got[M.stamp_ns(msg)] = (time.monotonic(), table)

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.rclpy.spin_once(self.node, timeout_sec=max(0.0, min(0.01, end - time.monotonic())))

    def wait_matched(self, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if min(p.get_subscription_count() for p in (self.pub_info, self.pub_det)) > 0 and \
                    self.node.count_publishers(self.tracks_topic) > 0:
                return True
            self.spin_for(0.1)
        return False

    def play(self, scene: Scene, frames, stamp0: int, image_override=None, info_override=None, raw_dets=None) -> list[int]:
        """Publish ``frames`` of the scene at 10 Hz from stamp ``stamp0``; returns the stamps sent."""
        from reidmot.ros import messages as M

        stamps = []
        t_next = time.monotonic()
        for k, f in enumerate(frames):
            s = stamp0 + k * PERIOD_NS
            info = M.camera_info_msg(scene.calib, scene.size, s) if info_override is None else info_override(s)
            self.pub_info.publish(M.serialize(info, M.CAMERA_INFO))
            if image_override is None:
                img = M.image_to_msg(scene.images[f][:, :, ::-1], s)
                img.encoding = "bgr8"  # a camera driver's usual encoding
                self.pub_img.publish(M.serialize(img, M.IMAGE))
            else:
                data = image_override(s)
                self.pub_img.publish(data if isinstance(data, bytes) else M.serialize(data, M.IMAGE))
            dets = M.serialize(M.detections_to_cloud(scene.detections(f), s), M.POINTCLOUD2) if raw_dets is None \
                else raw_dets(s, f)
            self.sent[s] = time.monotonic()
            self.pub_det.publish(dets)
            stamps.append(s)
            t_next += 0.1
            self.spin_for(max(0.0, t_next - time.monotonic()))
        return stamps

    def close(self) -> None:
        self.node.destroy_node()
        self.rclpy.shutdown()


def compare(stamps, got, expected) -> dict:
    """Answered frames, latency and agreement of IDs/boxes with the offline tables (same order as stamps)."""
    from reidmot.ros import messages as M

    box = [M.TRACK_FIELDS.index(c) for c in ("x", "y", "z", "l", "w", "h")]
    answered = [s for s in stamps if s in got]
    same_ids, max_diff = 0, 0.0
    for s, exp in zip(stamps, expected, strict=True):
        if s not in got:
            continue
        table = got[s][1]
        a = {int(r[0]): r[box] for r in table}
        b = {int(r[0]): r[box] for r in exp}
        if a.keys() == b.keys():
            same_ids += 1
            if a:
                max_diff = max(max_diff, max(float(np.abs(a[i] - b[i]).max()) for i in a))
    return {"answered": len(answered), "same_ids": same_ids, "max_box_diff_m": max_diff}


def persistence(stamps, got, expected, tol: float = 0.3) -> dict:
    """Whether identities persist as offline: each offline track ID is paired per frame with the node's track at the
    same position (within ``tol`` m); an offline ID seen under several node IDs is a fragmentation, a node ID that
    covers several offline IDs a merge. Label values may differ (a dropped frame shifts the order of births)."""
    from reidmot.ros import messages as M

    pos = [M.TRACK_FIELDS.index(c) for c in ("x", "z")]
    pairs: dict[int, set] = {}
    back: dict[int, set] = {}
    for s, exp in zip(stamps, expected, strict=True):
        if s not in got:
            continue
        table = got[s][1]
        for r in exp:
            d = np.linalg.norm(table[:, pos] - r[pos], axis=1) if len(table) else np.array([])
            if len(d) and d.min() <= tol:
                nid, oid = int(table[int(d.argmin()), 0]), int(r[0])
                pairs.setdefault(oid, set()).add(nid)
                back.setdefault(nid, set()).add(oid)
    return {"offline_ids": len({int(r[0]) for e in expected for r in e}), "paired_offline_ids": len(pairs),
            "offline_ids_under_one_node_id": sum(len(v) == 1 for v in pairs.values()),
            "node_ids_covering_one_offline_id": sum(len(v) == 1 for v in back.values()), "node_ids": len(back)}


def latency(stamps, sent, got) -> dict:
    lat = np.array([1000.0 * (got[s][0] - sent[s]) for s in stamps if s in got])
    if not len(lat):
        return {"p50_ms": None, "p95_ms": None}
    return {"p50_ms": round(float(np.percentile(lat, 50)), 1), "p95_ms": round(float(np.percentile(lat, 95)), 1),
            "max_ms": round(float(lat.max()), 1)}


def summary_counts(text: str) -> dict:
    m = re.search(r"frames received (\d+), tracked (\d+), dropped (\d+) (\{[^}]*\}); missing upstream (\d+), "
                  r"without image (\d+), resets (\d+)", text)
    if not m:
        return {}
    return {"received": int(m[1]), "tracked": int(m[2]), "dropped": int(m[3]), "dropped_by_cause": ast.literal_eval(m[4]),
            "missing_upstream": int(m[5]), "without_image": int(m[6]), "resets": int(m[7])}


def run_stream_checks(args, work: Path, domain: int) -> dict:
    from reidmot.ros import messages as M
    from reidmot.tracking.config import get_preset

    simulate(work / "sim", args.frames, args.scenario, lidar=False)
    scene = Scene(work / "sim", args.frames)
    ns = f"/check_{os.getpid()}"
    params = {"detections_topic": f"{ns}/detections", "image_topic": f"{ns}/image",
              "camera_info_topic": f"{ns}/camera_info", "markers_topic": f"{ns}/markers", "tracks_topic": f"{ns}/tracks",
              "status_topic": f"{ns}/status", "diagnostics_topic": f"{ns}/diagnostics", "ego_motion": "false",
              "input_reliability": args.reliability, "log_throttle": 30.0}
    cfg = get_preset("default").replace(ego_motion=False)
    embedder = None
    if args.reid != "none":
        from reidmot.data.shared import shared_data_dir

        params.update(reid_model=args.reid, association="two_step")
        cfg = cfg.replace(association="two_step")
        if args.reid in REID_WEIGHTS:
            params["reid_weights"] = str(shared_data_dir() / REID_WEIGHTS[args.reid])
        from reidmot.online.appearance import AppearanceSettings, EmbedderFactory

        embedder = EmbedderFactory(AppearanceSettings(model=args.reid, weights=params.get("reid_weights"))).get()
    node = NodeProcess(params, domain, work / "node.log", fastdds=args.fastdds)
    results: dict = {"params": params}
    player = Player(ns)
    try:
        t0 = time.monotonic()
        ready = node.wait_for(r"ready: models loaded", 180)
        results["startup_s"] = round(time.monotonic() - t0, 2)
        assert ready, node.text()
        assert player.wait_matched(60), node.text()
        player.spin_for(2.0)  # input_reliability auto: the node matches the publishers' QoS within 1 s
        frames = list(range(args.frames))
        stamps = player.play(scene, frames, BASE)
        player.spin_for(2.0)
        exp = offline(scene, cfg, embedder, frames)
        results["stream"] = {"published": len(stamps), **compare(stamps, player.got, exp),
                             **latency(stamps, player.sent, player.got), **persistence(stamps, player.got, exp)}
        print("stream:", results["stream"], flush=True)
        phases = args.phases.split(",")
        stamp = BASE + args.frames * PERIOD_NS
        if "malformed" in phases:
            n0 = len(node.text().splitlines())

            def deep(s):
                return M.make(M.IMAGE, header=M.header(s, "camera"), height=scene.size[1], width=scene.size[0],
                              encoding="16UC1", step=2 * scene.size[0],
                              data=np.zeros(2 * scene.size[0] * scene.size[1], dtype=np.uint8))

            def short(s):
                m = M.image_to_msg(scene.images[0], s)
                m.step = 100
                return m

            def zero_info(s):
                m = M.camera_info_msg(scene.calib, scene.size, s)
                m.p = np.zeros(12)
                return m

            def nan_dets(s, f):
                d = scene.detections(f)
                b = d.boxes.copy()
                b[0, 0] = np.nan
                return M.serialize(M.table_to_cloud(np.column_stack([b, d.scores]), ("x", "y", "z", "ry", "l", "w", "h",
                                                                                     "score"), s), M.POINTCLOUD2)

            sent_bad = []
            for kind in (dict(image_override=deep), dict(image_override=short), dict(image_override=lambda s: b"\0\1\0\0"),
                         dict(info_override=zero_info), dict(raw_dets=nan_dets)):
                sent_bad += player.play(scene, range(5), stamp, **kind)
                stamp += 5 * PERIOD_NS
            recover = player.play(scene, range(5), stamp)
            stamp += 5 * PERIOD_NS
            player.spin_for(1.5)
            lines = node.text().splitlines()[n0:]
            conds = {p: sum(1 for ln in lines if re.search(p, ln)) for p in
                     ("16UC1", "step 100", "message dropped: SerdeError", "all-zero projection", "detection rows dropped")}
            results["malformed"] = {"alive": node.proc.poll() is None, "log_lines_per_condition": conds,
                                    "bad_frames_answered": sum(s in player.got for s in sent_bad),
                                    "bad_frames_sent": len(sent_bad),
                                    "recovery_frames_answered": sum(s in player.got for s in recover)}
            print("malformed:", results["malformed"], flush=True)
        if "gap" in phases:
            n0 = len(node.text().splitlines())
            player.spin_for(5.0)
            stamp += 50 * PERIOD_NS
            after = player.play(scene, range(10), stamp)
            stamp += 10 * PERIOD_NS
            player.spin_for(1.0)
            lines = node.text().splitlines()[n0:]
            results["gap"] = {"log_lines": sum("stamps jumped forward" in ln for ln in lines),
                              "answered_after": sum(s in player.got for s in after), "sent_after": len(after)}
            print("gap:", results["gap"], flush=True)
        if "param" in phases:
            from rclpy.parameter import Parameter
            from rclpy.parameter_client import AsyncParameterClient

            client = AsyncParameterClient(player.node, "reidmot_tracker")
            out = {"services_ready": client.wait_for_services(timeout_sec=120)}
            for name, value in (("max_age", 12), ("memory", "ema")):
                fut = client.set_parameters([Parameter(name, value=value)])
                player.rclpy.spin_until_future_complete(player.node, fut, timeout_sec=120)
                r = fut.result().results[0] if fut.done() and fut.result() is not None else None
                out[name] = {"successful": None, "reason": "no answer in 120 s"} if r is None else \
                    {"successful": r.successful, "reason": r.reason}
            after = player.play(scene, range(5), stamp)
            stamp += 5 * PERIOD_NS
            player.spin_for(1.0)
            out["applied_line"] = "parameters max_age=12: applied from the next frame" in node.text()
            out["answered_after"] = sum(s in player.got for s in after)
            results["param"] = out
            print("param:", out, flush=True)
        if "restart" in phases:
            n0 = len(node.text().splitlines())
            replay = player.play(scene, frames, BASE)  # the same stamps again, from the start
            player.spin_for(2.0)
            cfg_now = cfg.replace(max_age=12) if "param" in phases else cfg
            exp2 = offline(scene, cfg_now, embedder, frames)
            got2 = {s: v for s, v in player.got.items() if s in set(replay) and v[0] > player.sent[replay[0]] - 0.05}
            lines = node.text().splitlines()[n0:]
            results["restart"] = {"reset_lines": sum("time jumped back" in ln for ln in lines),
                                  **compare(replay, got2, exp2), "published": len(replay)}
            print("restart:", results["restart"], flush=True)
    finally:
        player.close()
        rc, took = node.stop(signal.SIGINT)
        text = node.text()
        results["exit"] = {"rc": rc, "seconds": round(took, 2), "traceback": "Traceback" in text}
        results["node_summary"] = summary_counts(text)
        results["node_summary_line"] = next((ln for ln in text.splitlines() if ln.startswith("reidmot ros2: frames")), "")
        results["node_warnings"] = [ln for ln in text.splitlines() if "[WARN]" in ln][:40]
        if args.keep_log:
            Path(args.keep_log).write_text(text)
    s = results.get("node_summary", {})
    if s:
        results["accounting"] = {"received": s["received"],
                                 "tracked_plus_dropped": s["tracked"] + s["dropped"],
                                 "answered_by_player": len(player.got)}
    print("exit:", results["exit"], "node summary:", s, flush=True)
    return results


def run_sigint_loop(args, work: Path, domain: int) -> dict:
    """K node processes, each stopped by a signal at a random moment (starting / idle / mid-inference)."""
    from reidmot.ros import messages as M

    simulate(work / "sim_lidar", 3, args.scenario, lidar=True)
    pts = np.fromfile(work / "sim_lidar" / "training" / "velodyne" / "0000" / "000000.bin", dtype=np.float32).reshape(-1, 4)
    calib_file = work / "sim_lidar" / "training" / "calib" / "0000.txt"
    rng = random.Random(args.seed)
    runs = []
    import rclpy
    from sensor_msgs.msg import PointCloud2

    rclpy.init()
    pub_node = rclpy.create_node("sigint_player")
    ns = f"/sigint_{os.getpid()}"
    pub = pub_node.create_publisher(PointCloud2, f"{ns}/points", 10)
    params = {"lidar_topic": f"{ns}/points", "calib_file": str(calib_file), "markers_topic": f"{ns}/markers",
              "tracks_topic": f"{ns}/tracks", "status_topic": f"{ns}/status", "diagnostics_topic": f"{ns}/diag",
              "ego_motion": "false", "allow_untrained": "true", "reid_threads": 1}
    try:
        for i in range(args.sigint_runs):
            sig = signal.SIGTERM if i % 5 == 4 else signal.SIGINT
            moment = ("starting", "idle", "inference")[i % 3]
            node = NodeProcess(params, domain, work / f"sigint_{i}.log")
            if moment == "starting":
                time.sleep(rng.uniform(0.2, 3.0))
            else:
                node.wait_for(r"ready: models loaded", 240)
                if moment == "inference":
                    end = time.monotonic() + 30
                    while pub.get_subscription_count() == 0 and time.monotonic() < end:
                        rclpy.spin_once(pub_node, timeout_sec=0.05)
                    time.sleep(1.2)  # input_reliability auto settles
                    pub.publish(M.serialize(M.points_to_cloud(pts, BASE + i * PERIOD_NS), M.POINTCLOUD2))
                    time.sleep(rng.uniform(0.2, 0.6))  # PointPillars takes 1-3 s per scan here
                else:
                    time.sleep(rng.uniform(0.0, 0.5))
            rc, took = node.stop(sig)
            text = node.text()
            want = 130 if sig == signal.SIGINT else 143
            # killed by the signal itself (before Python installed any handler): a shell reports that as 128 + n too
            runs.append({"signal": int(sig), "moment": moment, "rc": rc, "ok": rc in (want, -int(sig)),
                         "killed_by_signal": rc == -int(sig), "seconds": round(took, 2),
                         "traceback": "Traceback" in text, "was_tracking": "'shutdown': 1" in text})
            print(f"signal run {i}: {runs[-1]}", flush=True)
    finally:
        pub_node.destroy_node()
        rclpy.shutdown()
    secs = [r["seconds"] for r in runs]
    return {"runs": len(runs), "exit_code_right": sum(r["ok"] for r in runs),
            "killed_by_signal_before_handlers": sum(r["killed_by_signal"] for r in runs),
            "tracebacks": sum(r["traceback"] for r in runs),
            "max_s": max(secs), "p95_s": round(float(np.percentile(secs, 95)), 2),
            "within_2s": sum(s <= 2.0 for s in secs),
            "mid_inference": sum(r["moment"] == "inference" and r["was_tracking"] for r in runs),
            "by_moment": {m: sum(r["moment"] == m for r in runs) for m in ("starting", "idle", "inference")}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--scenario", default="crowd")
    ap.add_argument("--reid", default="none", help="none | color_histogram | osnet_x0_25 (weights from shared data)")
    ap.add_argument("--reliability", default="auto", help="the node's input_reliability")
    ap.add_argument("--fastdds", action="store_true", help="the node with --fastdds-profile (the player on defaults)")
    ap.add_argument("--phases", default="stream,malformed,gap,param,restart",
                    help="comma-separated (stream always runs unless 'none')")
    ap.add_argument("--sigint-runs", type=int, default=0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None, help="write the results here")
    ap.add_argument("--keep-log", default=None, help="write the node's whole log here")
    args = ap.parse_args()
    domain = 120 + os.getpid() % 60
    os.environ.update({k: v for k, v in _env(domain).items() if k.startswith(("ROS_", "RMW_"))})  # the player too
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    out: dict = {"load_average_before": os.getloadavg()}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        if args.phases != "none":
            out.update(run_stream_checks(args, work, domain))
        if args.sigint_runs:
            out["signals"] = run_sigint_loop(args, work, domain)
            print("signals:", out["signals"], flush=True)
    out["load_average_after"] = os.getloadavg()
    print("load average before/after:", out["load_average_before"], out["load_average_after"])
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1, default=str))


if __name__ == "__main__":
    main()
