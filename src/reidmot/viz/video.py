"""Annotated tracking videos: track boxes and IDs over the camera image, a bird's-eye view beside it.

:func:`render_tracking_video` reads a KITTI-layout sequence (images, calibration, optional LiDAR,
ground truth and poses) and a KITTI tracking result file and writes an animated GIF (Pillow) or an
MP4 (OpenCV). Drawing uses Pillow only (no matplotlib), so a few hundred frames render quickly.

Camera panel: each track's 3D box projected with ``P2`` as a wireframe in its ID colour, with the ID
above it; ground truth optionally as thin grey 2D boxes. Bird's-eye view (the current camera frame,
x right, z up the panel): LiDAR returns (if the sequence has scans) as dots, ground-truth footprints
in grey, track footprints with a heading tick, ID and a short trail (trails use the poses, when
present, so they stay put while the robot moves).
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reidmot.data.kitti import KittiTracking, read_poses
from reidmot.data.results import read_tracking_results
from reidmot.geometry.boxes import bev_corners, box_corners

_EDGES = ((0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7))


def id_colour(track_id: int) -> tuple[int, int, int]:
    """A stable, well-separated colour per track id."""
    h = (int(track_id) * 0.61803398875) % 1.0
    r, g, b = colorsys.hsv_to_rgb(h, 0.85, 1.0)
    return int(r * 255), int(g * 255), int(b * 255)


@dataclass
class BevView:
    """The bird's-eye-view window: ``x`` in ``[-x_range, x_range]``, ``z`` in ``[z_min, z_max]`` (metres)."""

    x_range: float = 20.0
    z_min: float = -2.0
    z_max: float = 38.0
    size: int = 375  # panel height in pixels (width follows the aspect)

    @property
    def width(self) -> int:
        return int(round(self.size * 2 * self.x_range / (self.z_max - self.z_min)))

    def to_px(self, x, z):
        s = self.size / (self.z_max - self.z_min)
        return (np.asarray(x) + self.x_range) * s, (self.z_max - np.asarray(z)) * s


def _rows_by_frame(rows):
    out: dict[int, list] = {}
    for r in rows:
        out.setdefault(int(r.frame), []).append(r)
    return out


def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1
        return ImageFont.load_default()


def draw_bev(points_cam: np.ndarray | None, gt_boxes: np.ndarray, tracks: list, view: BevView,
             trails: dict | None = None, occluder_points: np.ndarray | None = None, font_scale: float = 1.0):
    """A bird's-eye-view panel (PIL image) in the current camera frame.

    ``tracks`` are ``(track_id, box (7,))`` pairs; ``trails`` maps track ids to ``(k, 2)`` past
    ``(x, z)`` positions in the current camera frame. ``font_scale`` enlarges the text (and the ID labels)
    for a video that is scaled down afterwards, so that it stays readable at the output size.
    """
    fs = float(font_scale)
    from PIL import Image, ImageDraw

    W, H = view.width, view.size
    img = Image.new("RGB", (W, H), (18, 20, 26))
    dr = ImageDraw.Draw(img)
    for zr in range(0, int(view.z_max) + 1, 10):  # range rings every 10 m
        _x, y = view.to_px(0, zr)
        dr.line([(0, float(y)), (W, float(y))], fill=(40, 44, 54))
        dr.text((3, float(y) - 12 * fs), f"{zr} m", fill=(120, 126, 140), font=_font(int(11 * fs)))
    if points_cam is not None and len(points_cam):
        p = points_cam
        keep = (np.abs(p[:, 0]) < view.x_range) & (p[:, 2] > view.z_min) & (p[:, 2] < view.z_max) & (p[:, 1] < 1.5)
        p = p[keep]
        u, v = view.to_px(p[:, 0], p[:, 2])
        arr = np.asarray(img).copy()
        ui, vi = u.astype(int).clip(0, W - 1), v.astype(int).clip(0, H - 1)
        hgt = 1.65 - p[:, 1]  # height above the ground (the camera is 1.65 m up)
        ground = hgt < 0.15
        arr[vi[ground], ui[ground]] = (58, 62, 74)
        t = np.clip(hgt[~ground] / 2.0, 0, 1)[:, None]
        col = (np.array([[60, 200, 255]]) * (1 - t) + np.array([[255, 230, 90]]) * t).astype(np.uint8)
        o = np.argsort(hgt[~ground])
        vo, uo = vi[~ground][o], ui[~ground][o]
        for dv, du in ((0, 0), (1, 0), (0, 1), (1, 1)):  # 2x2 dots: still visible when the video is scaled down
            arr[np.minimum(vo + dv, H - 1), np.minimum(uo + du, W - 1)] = col[o]
        img = Image.fromarray(arr)
        dr = ImageDraw.Draw(img)
    # field of view
    for sgn in (-1, 1):
        x0, y0 = view.to_px(0, 0)
        x1, y1 = view.to_px(sgn * 0.87 * view.z_max, view.z_max)
        dr.line([(float(x0), float(y0)), (float(x1), float(y1))], fill=(60, 66, 80))
    for b in gt_boxes:
        c = bev_corners(b[None])[0]
        u, v = view.to_px(c[:, 0], c[:, 1])
        dr.polygon(list(zip(u.tolist(), v.tolist(), strict=True)), outline=(150, 150, 150))
    font = _font(int(13 * fs))
    for tid, pts in (trails or {}).items():
        if len(pts) > 1:
            u, v = view.to_px(pts[:, 0], pts[:, 1])
            dr.line(list(zip(u.tolist(), v.tolist(), strict=True)), fill=id_colour(tid), width=1)
    for tid, b in tracks:
        col = id_colour(tid)
        c = bev_corners(np.asarray(b)[None])[0]
        u, v = view.to_px(c[:, 0], c[:, 1])
        dr.polygon(list(zip(u.tolist(), v.tolist(), strict=True)), outline=col, width=2)
        cx, cz = b[0], b[2]
        hx, hz = np.cos(b[3]), -np.sin(b[3])
        u0, v0 = view.to_px(cx, cz)
        u1, v1 = view.to_px(cx + 0.6 * hx, cz + 0.6 * hz)
        dr.line([(float(u0), float(v0)), (float(u1), float(v1))], fill=col, width=2)
        dr.text((float(u0) + 5 * fs, float(v0) - 15 * fs), str(tid), fill=col, font=font, stroke_width=max(1, int(fs)),
                stroke_fill=(0, 0, 0))
    ex, ey = view.to_px(0, 0)
    dr.polygon([(float(ex), float(ey) - 8), (float(ex) - 5, float(ey) + 4), (float(ex) + 5, float(ey) + 4)],
               fill=(255, 255, 255))
    return img


def draw_camera(image, calib, tracks: list, gt_boxes2d: np.ndarray | None = None, font_scale: float = 1.0):
    """Draw projected 3D track boxes with IDs (and thin grey ground-truth 2D boxes) onto a PIL image."""
    from PIL import ImageDraw

    fs = float(font_scale)
    dr = ImageDraw.Draw(image)
    font = _font(int(14 * fs))
    if gt_boxes2d is not None:
        for x1, y1, x2, y2 in gt_boxes2d:
            dr.rectangle([float(x1), float(y1), float(x2), float(y2)], outline=(200, 200, 200), width=1)
    if not tracks:
        return image
    boxes = np.array([b for _t, b in tracks])
    corners = box_corners(boxes)
    order = np.argsort(-boxes[:, 2])  # far first, so near boxes are drawn on top
    for i in order:
        tid = tracks[i][0]
        c = corners[i]
        if np.any(c[:, 2] < 0.3):
            continue
        uv, _ = calib.rect_to_image(c)
        col = id_colour(tid)
        for a, b in _EDGES:
            dr.line([tuple(uv[a]), tuple(uv[b])], fill=col, width=2)
        top = uv[4:].min(axis=0)
        label = str(tid)
        tw = (9 * len(label) + 6) * fs
        x0, y0 = float(uv[:, 0].min()), float(top[1]) - 18 * fs
        dr.rectangle([x0, y0, x0 + tw, y0 + 16 * fs], fill=col)
        dr.text((x0 + 3 * fs, y0 + 1 * fs), label, fill=(0, 0, 0), font=font)
    return image


LEGEND_GT = "grey = ground truth"


def _with_header(canvas, title: str | None, show_gt: bool):
    """The frame below a dark band with the title and the legend (drawn at the output size: readable as is)."""
    from PIL import Image, ImageDraw

    legend = ("colour = track (number = track ID)" + (f"   {LEGEND_GT}" if show_gt else "")
              + "   right: bird's-eye view, LiDAR points, rings every 10 m")
    lines = [t for t in (title, legend) if t]
    h = 8 + 20 * len(lines)
    out = Image.new("RGB", (canvas.size[0], canvas.size[1] + h), (12, 12, 16))
    out.paste(canvas, (0, h))
    dr = ImageDraw.Draw(out)
    y = 4
    if title:
        dr.text((8, y), title, fill=(255, 255, 255), font=_font(16))
        y += 20
    dr.text((8, y), legend, fill=(200, 200, 200), font=_font(13))
    return out


def render_tracking_video(
    sequence_root: Path,
    seq_name: str,
    results_file: Path,
    out_path: Path,
    max_frames: int | None = None,
    show_gt: bool = True,
    fps: float = 10.0,
    scale: float | None = None,
    bev: BevView | None = None,
    trail: int = 15,
    title: str | None = None,
) -> Path:
    """Write an annotated video of one tracked sequence.

    Args:
        sequence_root: the KITTI root (holding ``training/``) or the split folder itself.
        seq_name: sequence name, e.g. ``"0000"``.
        results_file: KITTI tracking results of that sequence
            (``frame id type trunc occ alpha x1 y1 x2 y2 h w l x y z ry score``).
        out_path: ``.gif`` (Pillow) or ``.mp4`` / ``.avi`` (OpenCV).
        max_frames: render at most this many frames (from the first).
        show_gt: draw the ground truth (grey) too, when the sequence has labels.
        fps: frames per second of the video.
        scale: resize factor of the output (default 0.6 for GIF, 1.0 otherwise).
        bev: the bird's-eye-view window (default: fitted to the ground truth's depth range, 15–45 m ahead).
        trail: frames of track history drawn in the bird's-eye view.
        title: a line above the frames (e.g. which run it is: geometry only, or with appearance); a legend
            line follows it. Text and ID labels are drawn at a size readable at the output scale.

    Returns:
        ``out_path``.
    """
    from PIL import Image

    sequence_root, out_path = Path(sequence_root), Path(out_path)
    ds = KittiTracking(sequence_root)
    seq = ds.sequence(seq_name)
    calib = seq.calibration()
    n = seq.num_frames()
    if max_frames is not None:
        n = min(n, int(max_frames))
    rows = _rows_by_frame(read_tracking_results(results_file))
    labels = seq.labels() if (show_gt and seq.has_labels()) else None
    poses = None
    for cand in (ds.root / "poses" / f"{seq.name}.txt", ds.split_root.parent / "poses" / f"{seq.name}.txt"):
        if cand.is_file():
            poses = read_poses(cand)
            break
    view = bev
    if view is None:
        view = BevView()
        if labels is not None and len(labels):
            zf = float(np.percentile(labels.boxes[:, 2], 95)) + 4.0
            z_max = float(np.clip(zf, 15.0, 45.0))
            view = BevView(x_range=round(0.55 * z_max, 1), z_min=-2.0, z_max=z_max)
    is_gif = out_path.suffix.lower() == ".gif"
    scale = (0.6 if is_gif else 1.0) if scale is None else scale
    history: dict[int, list] = {}
    frames_out = []
    writer = None
    size_img = None
    for f in range(n):
        ip = seq.image_path(f)
        if ip.is_file():
            with Image.open(ip) as im:
                img = im.convert("RGB")
        else:
            w = int(round(calib.P2[0, 2] * 2))
            h = int(round(calib.P2[1, 2] * 2))
            img = Image.new("RGB", (w, h), (30, 30, 30))
        if size_img is None:
            size_img = img.size
        elif img.size != size_img:
            img = img.resize(size_img)
        tracks = [(int(r.track_id), np.asarray(r.box, dtype=float)) for r in rows.get(f, [])]
        gt_b, gt_2d = np.zeros((0, 7)), None
        if labels is not None:
            lf = labels.in_frame(f).of_class("Pedestrian", "Person")
            gt_b, gt_2d = lf.boxes, lf.boxes2d
        fs = max(1.0, 1.0 / scale)
        draw_camera(img, calib, tracks, gt_2d, font_scale=fs)
        # trails in the world frame (via the poses) shown in the current camera frame
        T = poses[f] if poses is not None and f < len(poses) else np.eye(4)
        for tid, b in tracks:
            pw = T @ np.array([b[0], b[1], b[2], 1.0])
            history.setdefault(tid, []).append((f, pw[0], pw[2]))
        Tinv = np.linalg.inv(T)
        trails = {}
        for tid, hist in history.items():
            pts = [(x, z) for (ff, x, z) in hist if f - trail <= ff <= f]
            if len(pts) > 1:
                P = np.array([[x, 0.0, z, 1.0] for x, z in pts]) @ Tinv.T
                trails[tid] = P[:, [0, 2]]
        pts_cam = None
        vp = seq.velodyne_path(f)
        if vp.is_file():
            pts_cam = calib.lidar_to_rect(seq.read_velodyne(f))
        view_h = img.size[1]
        v = BevView(view.x_range, view.z_min, view.z_max, view_h)
        panel = draw_bev(pts_cam, gt_b, tracks, v, trails, font_scale=fs)
        canvas = Image.new("RGB", (img.size[0] + panel.size[0], view_h))
        canvas.paste(img, (0, 0))
        canvas.paste(panel, (img.size[0], 0))
        from PIL import ImageDraw

        ImageDraw.Draw(canvas).text((8, 6), f"frame {f}", fill=(255, 255, 255), font=_font(int(16 * fs)),
                                    stroke_width=max(1, int(fs)), stroke_fill=(0, 0, 0))
        if scale != 1.0:
            canvas = canvas.resize((int(canvas.size[0] * scale), int(canvas.size[1] * scale)), Image.BILINEAR)
        canvas = _with_header(canvas, title, show_gt=labels is not None)
        if is_gif:
            frames_out.append(canvas.quantize(colors=192, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE))
        else:
            import cv2

            if writer is None:
                out_path.parent.mkdir(parents=True, exist_ok=True)
                fourcc = cv2.VideoWriter_fourcc(*("mp4v" if out_path.suffix.lower() == ".mp4" else "MJPG"))
                writer = cv2.VideoWriter(str(out_path), fourcc, fps, canvas.size)
            writer.write(cv2.cvtColor(np.asarray(canvas), cv2.COLOR_RGB2BGR))
    if is_gif:
        if not frames_out:
            raise ValueError(f"sequence {seq_name}: no frames to render")
        out_path.parent.mkdir(parents=True, exist_ok=True)
        tmp = out_path.with_name(f".{out_path.name}.tmp.gif")
        frames_out[0].save(tmp, save_all=True, append_images=frames_out[1:], duration=int(round(1000 / fps)), loop=0,
                           optimize=False)
        tmp.replace(out_path)
    elif writer is not None:
        writer.release()
    return out_path
