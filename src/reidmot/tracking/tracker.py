"""The online 3D multi-object tracker: ``Tracker.update(detections) -> tracks``.

One ``Tracker`` per sequence; track IDs start at 1 and are allocated by the instance (no global
counter). Each call runs the staged life cycle, top to bottom:

1. **predict** every track with the constant-velocity Kalman filter;
2. **associate** detections with predicted boxes (strategy from the config: geometry, appearance,
   weighted sum or 2-step cascade; with ``recovery_tracks="confirmed"`` only confirmed tracks may
   take an appearance-only match);
3. **update** matched tracks (orientation-corrected Kalman update, or with ``recovery_update="reinit"``
   a restart at the detection for an appearance-only match; appearance memory);
4. **birth**: unmatched detections (above ``birth_min_score``) start new tracks;
5. **output** the reportable tracks, then **delete** tracks unmatched for ``max_age`` frames.

Boxes are ``[x, y, z, ry, l, w, h]`` in the rectified camera frame of the *current* frame (bottom
centre, y down). With ``ego_motion`` and a pose per frame, tracks are kept in the first frame's
camera frame and mapped back for output. Nothing is read from disk.

Storage: all per-track numbers live in one float table ``(capacity, 26)`` whose first
``num_tracks`` rows are the live tracks (columns below), plus an object array of class labels.
Steps 1 and 3 are batched over tracks, a frame's births are one block copy and a deletion one
compaction, so a frame costs a fixed, small number of NumPy calls whatever the number of tracks.
The Kalman covariance is kept in the compact form of :class:`~reidmot.tracking.kalman.CompactKalman`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from reidmot.data.detections import Detections3D
from reidmot.geometry.frames import pose_to_4x4, transform_boxes
from reidmot.geometry.projection import project_boxes_to_image
from reidmot.tracking.association import Matches, associate, geometry_affinity
from reidmot.tracking.config import TrackerConfig
from reidmot.tracking.embeddings import (
    PRIORITY_ASSOCIATION,
    PRIORITY_BIRTH,
    PRIORITY_NAMES,
    PRIORITY_NEAR,
    PRIORITY_NO_TEMPLATE,
    PRIORITY_PERIODIC,
    PRIORITY_RETURNING,
    FrameEmbeddings,
)
from reidmot.tracking.gallery import LostTrackGallery, track_descriptor
from reidmot.tracking.kalman import CompactKalman, KalmanModel, compact_to_full, wrap_pi_once
from reidmot.tracking.memory import build_memory

TENTATIVE, CONFIRMED, COASTING = "tentative", "confirmed", "coasting"
SCORE_WATCH_FRAMES = 20  # frames with detections after which scores that never reach output_min_score are reported

# Columns of the track table. Counters and IDs are stored as floats (exact below 2**53).
_X = slice(0, 10)  # Kalman state (x, y, z, ry, l, w, h, vx, vy, vz): metres, radians, metres/frame
_BOX = slice(0, 7)
_VEL = slice(7, 10)
_COV = slice(10, 14)  # compact covariance (a, b, c, d), see CompactKalman
_DET = slice(14, 20)  # last matched detection: box2d x1, y1, x2, y2 (pixels), score, alpha (rad)
_BOX2D = slice(14, 18)
_SCORE, _ALPHA, _SCORE_SUM = 18, 19, 20  # score_sum: sum of the matched detections' scores
_HITS, _STREAK, _AGE, _TSU, _ID = 21, 22, 23, 24, 25  # matches, consecutive matches, frames, frames unmatched
_HITS_STREAK = slice(21, 23)
_AGE_TSU = slice(23, 25)
_CONFIRMED = 26  # 1.0 once the track has met the min_hits rule (never cleared: a miss does not re-impose it)
_EMB_FRAME = 27  # frame_count of the track's last embedding folded into its memory (-1: none yet)
_NUM_COLUMNS = 28
# A frame's detections as a table: box (7), box2d (4), score, alpha, score again (for score_sum),
# laid out so that columns 7–14 map onto the track columns 14–21.
_DET_TO_TRACK = slice(7, 14)


@dataclass(frozen=True)
class TrackOutput:
    """A reported track in the current frame.

    ``box`` is ``[x, y, z, ry, l, w, h]`` (current camera frame, bottom centre); ``box2d`` is
    ``[x1, y1, x2, y2]`` pixels (source per ``TrackerConfig.box2d_source``; NaN when unknown);
    ``velocity`` is ``(vx, vy, vz)`` in metres per frame.
    """

    track_id: int
    box: np.ndarray
    score: float
    box2d: np.ndarray
    label: str
    alpha: float
    state: str
    hits: int
    age: int
    time_since_update: int
    velocity: np.ndarray


class Tracker:
    """Online AB3DMOT-style tracker with optional appearance.

    Args:
        config: a :class:`TrackerConfig` (e.g. ``get_preset("paper")``).
        P2: optional ``(3, 4)`` camera matrix, needed when ``box2d_source`` projects 3D boxes.
        image_size: optional ``(width, height)`` to clip projected 2D boxes.
        kalman: noise model (AB3DMOT's by default).

    The appearance memory (``memory``) is only maintained for configurations that use appearance.

    **Embeddings on demand** (issue 20). ``update(detections, embed=f)``: ``f(indices) -> (k, d)`` float32 rows
    for those detections of the frame (L2-normalised; NaN: none, e.g. no usable crop), or embeddings attached to the
    detections (then the rows not asked for stay hidden). ``config.embed_policy`` says what is asked for:
    ``all`` (every detection: the results of before issue 20, byte for byte) or ``on_demand`` (for ``two_step``, after
    the geometric round: its leftover detections when a leftover track has a template, the detections that may be
    born, and the memory refreshes of :attr:`TrackerConfig.embed_refresh_every` / ``embed_refresh_near`` / tracks
    without a template / back from coasting; for ``wsum``/``emb`` the detections with a plausible pair, and births).
    Everything of a frame is asked for in **one** call of ``f``, within ``config.embed_max_crops`` and the call's
    ``max_crops``, in the priority order of :mod:`reidmot.tracking.embeddings`.

    The frame's requests live in :attr:`frame_embeddings` (a
    :class:`~reidmot.tracking.embeddings.FrameEmbeddings`). Another consumer (e.g. a gallery of lost tracks) asks
    the same way: a callable in :attr:`embedding_consumers`, ``consumer(tracker, frame_embeddings, matches)``,
    runs just before the frame's batch and adds ``frame_embeddings.request(indices, priority)``; ``matches`` is
    the association's result known at that moment (the geometric round's for ``two_step`` on demand, the final
    one on a frame without tracks) or ``None`` (asked before association: ``all``, ``wsum``/``emb``). After
    the batch, ``frame_embeddings.get(indices)`` returns rows (a late request is a second, counted batch).
    :attr:`embed_stats` counts detections, crops, batches and crops per priority over all frames.
    """

    def __init__(self, config: TrackerConfig, P2=None, image_size=None, kalman: KalmanModel | None = None):
        self.config = config
        self.P2 = None if P2 is None else np.asarray(P2, dtype=np.float64)
        self.image_size = image_size
        if config.box2d_source != "detection" and self.P2 is None:
            raise ValueError(f"box2d_source={config.box2d_source!r} needs the camera matrix P2")
        if config.emb_threshold == "auto" and config.uses_appearance:  # calibrated threshold (appear-reid):
            # resolved before a Tracker is built; a geometry-only config never reads it
            raise ValueError("TrackerConfig.emb_threshold='auto' must be resolved from the embedder's calibration "
                             "first (reidmot.online.appearance.resolve_emb_threshold)")
        self.kf = CompactKalman(kalman)
        self.frame_count = 0
        self._next_id = 1
        self._world_from_cam: np.ndarray | None = None
        self._uses_poses: bool | None = None  # with ego_motion: decided by the first frame, then fixed
        self.memory = build_memory(config.memory, config.window_size, config.ema_alpha, config.ema_convention)
        #: dead tracks' appearance, re-takeable by a new detection (issue 19; None: off)
        self.lost_gallery = (LostTrackGallery(config.lost_gallery_frames, config.lost_gallery_threshold,
                                              config.lost_gallery_max_speed, 0.1, config.lost_gallery_slack)
                             if config.lost_gallery_frames > 0 and config.uses_appearance else None)
        #: identities re-taken from the lost-track gallery so far
        self.retaken = 0
        self.last_matches: Matches | None = None
        #: cumulative wall time of each stage over all update() calls, seconds
        self.stage_seconds = {"predict": 0.0, "associate": 0.0, "update": 0.0, "birth_output": 0.0}
        self._table = np.zeros((16, _NUM_COLUMNS))
        self._labels = np.zeros(16, dtype=object)
        self._n = 0
        #: a new track may hold a yaw outside [-π, π]: the next prediction wraps it (AB3DMOT)
        self._unwrapped_yaw = False
        # a new track's row: zero velocity, initial covariance, one hit, age 0
        self._new_row = np.zeros(_NUM_COLUMNS)
        self._new_row[_COV] = self.kf.cov0
        self._new_row[_HITS_STREAK] = 1.0
        self._new_row[_EMB_FRAME] = -1.0
        #: this frame's :class:`~reidmot.tracking.embeddings.FrameEmbeddings` (``None`` without appearance)
        self.frame_embeddings: FrameEmbeddings | None = None
        #: ``consumer(tracker, frame_embeddings, matches)`` called before the frame's embeddings are resolved
        #: (``matches``: the geometric round's for ``two_step`` on demand, else ``None``): it may add requests
        self.embedding_consumers: list = []
        #: cumulative: frames with embeddings asked for, their detections, detections handed to the source
        #: (``crops``) and those that came back with an embedding (``embedded``), requests over the budget,
        #: batches (source calls), detections handed over per priority name
        self.embed_stats = {"frames": 0, "detections": 0, "crops": 0, "embedded": 0, "over_budget": 0, "batches": 0,
                            "by_priority": {}}
        #: [highest score, frames with detections, lowest score] until SCORE_WATCH_FRAMES frames were seen (then None)
        self._score_watch = [-np.inf, 0, np.inf] if config.output_min_score is not None else None

    def _watch_scores(self, scores: np.ndarray) -> None:
        """Warn once when the first :data:`SCORE_WATCH_FRAMES` frames with detections never reach the output
        threshold and every score lies in [0, 1] (probabilities passed as logits): otherwise nothing would be
        reported, silently. Logit scores (some outside [0, 1]) that start low are normal (4 of PointRCNN's 11
        KITTI val sequences): the command line checks whole detection files before tracking instead."""
        w = self._score_watch
        w[0] = max(w[0], float(scores.max()))
        w[2] = min(w[2], float(scores.min()))
        w[1] += 1
        if w[1] == SCORE_WATCH_FRAMES:
            thr = self.config.output_min_score
            if w[0] < thr and 0.0 <= w[2] and w[0] <= 1.0:
                from reidmot.log import get_logger

                get_logger(__name__).warning(
                    f"no detection score of the first {SCORE_WATCH_FRAMES} frames with detections reaches "
                    f"output_min_score={thr} (all in [0, 1], the highest {w[0]:.3g}; thresholds are logits): nothing "
                    "is reported; probabilities are passed with Detections3D(..., score_scale='probability')")
            self._score_watch = None

    def _refuse_unscored(self) -> None:
        """Detections built without ``scores`` cannot pass a score threshold meaningfully: say so."""
        cfg = self.config
        used = [f"{k}={getattr(cfg, k)}" for k in ("birth_min_score", "output_min_score")
                if getattr(cfg, k) is not None]
        if used:
            raise ValueError(
                f"detections without scores, but TrackerConfig {cfg.name!r} filters on scores ({', '.join(used)}, "
                "logits): pass scores=... (with score_scale='probability' for scores in [0, 1]) or use a config "
                f"without score thresholds, e.g. get_preset({cfg.name!r}).replace(output_min_score=None)")

    # ------------------------------------------------------------------ track arrays (views)
    def __len__(self) -> int:
        return self._n

    @property
    def num_tracks(self) -> int:
        return self._n

    @property
    def x(self) -> np.ndarray:
        """``(T, 10)`` Kalman states (view)."""
        return self._table[: self._n, _X]

    @property
    def P(self) -> np.ndarray:
        """``(T, 10, 10)`` Kalman covariances (rebuilt from the compact form)."""
        return compact_to_full(self._table[: self._n, _COV])

    @property
    def ids(self) -> np.ndarray:
        return self._table[: self._n, _ID].astype(np.int64)

    @property
    def hits(self) -> np.ndarray:
        return self._table[: self._n, _HITS].astype(np.int64)

    @property
    def streak(self) -> np.ndarray:
        """Consecutive matches up to this frame (0 for a track unmatched in the last update)."""
        t = self._table[: self._n]
        return np.where(t[:, _TSU] == 0, t[:, _STREAK], 0).astype(np.int64)

    @property
    def age(self) -> np.ndarray:
        return self._table[: self._n, _AGE].astype(np.int64)

    @property
    def tsu(self) -> np.ndarray:
        """Frames since the last match."""
        return self._table[: self._n, _TSU].astype(np.int64)

    @property
    def det_box2d(self) -> np.ndarray:
        return self._table[: self._n, _BOX2D]

    @property
    def det_score(self) -> np.ndarray:
        return self._table[: self._n, _SCORE]

    @property
    def det_alpha(self) -> np.ndarray:
        return self._table[: self._n, _ALPHA]

    @property
    def det_label(self) -> np.ndarray:
        return self._labels[: self._n]

    @property
    def score_sum(self) -> np.ndarray:
        return self._table[: self._n, _SCORE_SUM]

    @property
    def matched_now(self) -> np.ndarray:
        """Tracks matched (or born) in the last update."""
        return self._table[: self._n, _TSU] == 0

    def reset(self) -> None:
        """Forget every track and restart ID allocation (a new sequence)."""
        self.__init__(self.config, self.P2, self.image_size, self.kf.model)

    # ------------------------------------------------------------------ main step
    def update(self, detections: Detections3D | None, pose=None, embed=None,
               max_crops: int | None = None) -> list[TrackOutput]:
        """Process one frame and return the tracks to report in it.

        Args:
            detections: this frame's detections (camera frame of this frame); ``None`` = none.
                ``detections.embeddings`` (optional, L2-normalised, NaN rows = missing) feed the
                appearance association.
            pose: optional ``(3, 4)``/``(4, 4)`` pose of this frame's camera in the world (first
                frame) camera frame; used when ``config.ego_motion`` is on.
            embed: optional ``embed(indices) -> (k, d)`` float32 rows (L2-normalised, NaN = no embedding) for
                the detections ``indices`` of this frame, used when ``detections.embeddings`` is ``None``
                and the configuration uses appearance: called once per frame, with the detections the
                ``embed_policy`` asks for (see the class docstring).
            max_crops: this frame's budget of embedded detections (the smaller of it and
                ``config.embed_max_crops`` applies; ``None``: none), e.g. from a milliseconds budget.
        """
        cfg = self.config
        clock = time.perf_counter
        t0 = clock()
        self.frame_count += 1
        n_det = 0 if detections is None else len(detections)
        if n_det and detections.score_scale == "none":
            self._refuse_unscored()
        if n_det and self._score_watch is not None:
            self._watch_scores(detections.scores)
        det_boxes = detections.boxes if n_det else None
        world_from_cam = None
        if cfg.ego_motion:
            if self._uses_poses is None:
                self._uses_poses = pose is not None
            elif self._uses_poses != (pose is not None):
                raise ValueError(
                    f"ego_motion: frame {self.frame_count - 1} of this tracker "
                    f"{'has no pose, but earlier frames had one' if pose is None else 'has a pose, but earlier frames had none'}"
                    " (tracks would mix the world frame and the camera frame); give a pose for every frame or none"
                )
        if cfg.ego_motion and pose is not None:
            world_from_cam = pose_to_4x4(pose)
            if n_det:
                det_boxes = transform_boxes(det_boxes, world_from_cam)
        self._world_from_cam = world_from_cam
        uses_memory = cfg.uses_appearance
        fe = None  # this frame's embeddings, asked for on demand (reidmot.tracking.embeddings)
        if uses_memory and n_det:
            source = detections.embeddings if detections.embeddings is not None else embed
            if source is not None:
                budgets = [b for b in (cfg.embed_max_crops, max_crops) if b is not None]
                fe = FrameEmbeddings(n_det, source, detections.scores, min(budgets) if budgets else None)
        self.frame_embeddings = fe
        on_demand = fe is not None and cfg.embed_policy == "on_demand"
        if fe is not None and not on_demand:  # every detection, in one batch (before issue 20: always)
            fe.request_all()
            self._consumer_requests(fe, None)
            fe.resolve()

        # 1. predict
        n = self._n
        tracks = self._table[:n]
        if n:
            if cfg.count_consecutive_hits:  # tracks unmatched in the last frame lose their streak
                tracks[:, _STREAK] *= tracks[:, _TSU] == 0
            self.kf.predict(tracks[:, _X], tracks[:, _COV])
            if self._unwrapped_yaw:
                tracks[:, 3] = wrap_pi_once(tracks[:, 3])
                self._unwrapped_yaw = False
            tracks[:, _AGE_TSU] += 1.0

        # 2. associate
        t1 = clock()
        similarity = None
        recoverable = None
        if n_det and n and cfg.recovery_tracks == "confirmed":
            recoverable = tracks[:, _CONFIRMED] > 0
        aff = None
        on_geometric = None
        if fe is not None and n:
            if not on_demand:
                emb = fe.rows
                if emb is None:
                    similarity = None
                elif cfg.association == "two_step":  # only the leftovers of the geometric round need appearance
                    def similarity(d_idx, t_idx, _emb=emb):
                        return self.memory.similarity(_emb[d_idx], tracks=t_idx).T
                else:
                    similarity = self.memory.similarity(emb).T  # (n_det, T)
            elif cfg.association == "two_step" and not cfg.appearance_when_ambiguous:
                def on_geometric(geo, _boxes=det_boxes, _rec=recoverable):
                    self._request_two_step(fe, geo, _boxes, tracks, _rec)

                def similarity(d_idx, t_idx):
                    emb = fe.rows
                    if emb is None:
                        return np.full((len(d_idx), len(t_idx)), np.nan)
                    return self.memory.similarity(emb[d_idx], tracks=t_idx).T
            else:  # wsum / emb / appearance_when_ambiguous (needs the similarity before its geometric stage)
                aff = geometry_affinity(det_boxes, tracks[:, _BOX], cfg.geometry_metric)
                self._request_fused(fe, aff, detections.scores)
                emb = fe.resolve()
                similarity = None if emb is None else self.memory.similarity(emb).T
        if n_det and n:
            matches, _ = associate(cfg, det_boxes, tracks[:, _BOX], similarity, recoverable, affinity=aff,
                                   on_geometric=on_geometric)
        else:
            matches = Matches.none(n_det, n)
        if on_demand and not fe.resolved:  # the geometric round did not run (no tracks): births only
            self._request_births(fe, matches.unmatched_dets, detections.scores)
            self._consumer_requests(fe, matches)
            fe.resolve()
        emb_rows = None if fe is None else fe.rows
        self.last_matches = matches
        self._count_embeddings(fe)

        # 3. update matched tracks
        t2 = clock()
        det_table = None
        if n_det:
            s = detections.scores[:, None]
            det_table = np.concatenate([det_boxes, detections.boxes2d, s, detections.alphas[:, None], s], axis=1)
        pairs = matches.pairs
        if len(pairs):
            d_idx, t_idx = pairs[:, 0], pairs[:, 1]
            rows = tracks[t_idx]
            matched = det_table[d_idx]
            self.kf.update(rows[:, _X], rows[:, _COV], matched[:, _BOX])
            if cfg.recovery_update == "reinit" and matches.appearance_only is not None and matches.appearance_only.any():
                # an appearance-only match restarts the motion model at the detection: box, zero
                # velocity, initial covariance (instead of a Kalman update pulled across the gap)
                ao = matches.appearance_only
                rows[ao, _BOX] = matched[ao, _BOX]
                rows[ao, _VEL] = 0.0
                rows[ao, _COV] = self.kf.cov0
            rows[:, _DET] = matched[:, 7:13]
            rows[:, _SCORE_SUM] += matched[:, 11]
            rows[:, _HITS_STREAK] += 1.0
            rows[:, _TSU] = 0.0
            tracks[t_idx] = rows
            self._labels[t_idx] = detections.labels[d_idx]
            if uses_memory and emb_rows is not None:
                got = emb_rows[d_idx]
                self.memory.update(t_idx, got)
                tracks[t_idx[np.all(np.isfinite(got), axis=1)], _EMB_FRAME] = self.frame_count

        # 4. birth
        t3 = clock()
        new = matches.unmatched_dets
        if cfg.birth_min_score is not None and len(new):
            new = new[detections.scores[new] >= cfg.birth_min_score]
        if len(new):
            born_at = self._n
            self._birth(det_table, detections, new, emb_rows)
            if self.lost_gallery is not None and emb_rows is not None:
                self._retake_lost(new, det_boxes, emb_rows, born_at)

        # 5. output, then delete
        if self._n:
            self._confirm()
        out = self._output()
        n = self._n
        if n and self._table[:n, _TSU].max() >= cfg.max_age:
            if self.lost_gallery is not None:
                self._to_gallery(self._table[:n, _TSU] >= cfg.max_age)
            self._keep(self._table[:n, _TSU] < cfg.max_age)
        t4 = clock()
        st = self.stage_seconds
        st["predict"] += t1 - t0
        st["associate"] += t2 - t1
        st["update"] += t3 - t2
        st["birth_output"] += t4 - t3
        return out

    # ------------------------------------------------------------------ lost-track gallery (issue 19)
    def _to_gallery(self, dying: np.ndarray) -> None:
        """Confirmed tracks about to be deleted leave their appearance and last position in the gallery."""
        t = self._table[: self._n]
        for i in np.flatnonzero(dying & (t[:, _CONFIRMED] > 0)):
            desc = track_descriptor(self.memory, int(i))
            if desc is not None and np.isfinite(desc).all() and np.linalg.norm(desc) > 0:
                self.lost_gallery.add(int(t[i, _ID]), desc, t[i, [0, 2]], self.frame_count - int(t[i, _TSU]),
                                      lost_frame=self.frame_count)

    def _retake_lost(self, new: np.ndarray, det_boxes: np.ndarray, emb_rows: np.ndarray, born_at: int) -> None:
        """Tracks just born from detections ``new`` (rows ``born_at…``) whose detection re-takes a lost identity
        take that track's ID and are confirmed at once (the person was confirmed before)."""
        emb = emb_rows[new]
        ok = np.flatnonzero(np.all(np.isfinite(emb), axis=1))
        if len(ok) == 0:
            return
        for m in self.lost_gallery.match(emb[ok], det_boxes[new[ok]][:, [0, 2]], self.frame_count):
            row = born_at + int(ok[m.det])
            self._table[row, _ID] = m.track_id
            self._table[row, _CONFIRMED] = 1.0
            self.retaken += 1

    # ------------------------------------------------------------------ embeddings on demand
    def _request_births(self, fe: FrameEmbeddings, dets_idx: np.ndarray, scores: np.ndarray) -> None:
        """The detections among ``dets_idx`` that may start a track (``birth_min_score``)."""
        thr = self.config.birth_min_score
        idx = dets_idx if thr is None else dets_idx[scores[dets_idx] >= thr]
        fe.request(idx, PRIORITY_BIRTH)

    def _consumer_requests(self, fe: FrameEmbeddings, matches) -> None:
        for consumer in self.embedding_consumers:
            consumer(self, fe, matches)

    def _request_two_step(self, fe: FrameEmbeddings, geo: Matches, det_boxes: np.ndarray, tracks: np.ndarray,
                          recoverable) -> None:
        """``two_step`` on demand, after the geometric round: ask, in one batch, for the leftover detections (when
        a leftover track that may recover has a template; within ``two_step_max_distance`` of one when set), the
        detections that may start a track, and the memory refreshes of the geometric matches (no template yet,
        back from coasting, near another detection or track, or ``embed_refresh_every`` frames since the last)."""
        cfg = self.config
        ud, ut = geo.unmatched_dets, geo.unmatched_trks
        if recoverable is not None:
            ut = ut[recoverable[ut]]
        ut = ut[tracks[ut, _EMB_FRAME] >= 0]  # only a track with a template can be compared
        if len(ud) and len(ut):
            cand = ud
            if cfg.two_step_max_distance is not None:
                d = det_boxes[ud][:, None, [0, 2]] - tracks[ut][None, :, [0, 2]]
                cand = ud[(np.hypot(d[..., 0], d[..., 1]) <= cfg.two_step_max_distance).any(axis=1)]
            fe.request(cand, PRIORITY_ASSOCIATION)
        self._request_births(fe, ud, fe.scores)
        pairs = geo.pairs
        if len(pairs):
            d_idx, t_idx = pairs[:, 0], pairs[:, 1]
            last = tracks[t_idx, _EMB_FRAME]
            no_template = last < 0
            returning = tracks[t_idx, _TSU] >= 2  # unmatched in the previous frame (tsu was incremented)
            near = np.zeros(len(pairs), dtype=bool)
            if cfg.embed_refresh_near is not None:
                r2 = cfg.embed_refresh_near ** 2
                xz = det_boxes[:, [0, 2]]
                dd = ((xz[d_idx][:, None, :] - xz[None, :, :]) ** 2).sum(-1)
                dd[np.arange(len(pairs)), d_idx] = np.inf  # not the detection itself
                near = (dd < r2).any(axis=1)
                if len(tracks) > 1:
                    txz = tracks[:, [0, 2]]
                    dt = ((xz[d_idx][:, None, :] - txz[None, :, :]) ** 2).sum(-1)
                    dt[np.arange(len(pairs)), t_idx] = np.inf  # not the matched track
                    near |= (dt < r2).any(axis=1)
            periodic = self.frame_count - last >= cfg.embed_refresh_every
            fe.request(d_idx[no_template], PRIORITY_NO_TEMPLATE)
            fe.request(d_idx[returning], PRIORITY_RETURNING)
            fe.request(d_idx[near], PRIORITY_NEAR)
            fe.request(d_idx[periodic], PRIORITY_PERIODIC, rank=(self.frame_count - last)[periodic])  # oldest first
        self._consumer_requests(fe, geo)
        fe.resolve()

    def _request_fused(self, fe: FrameEmbeddings, aff: np.ndarray, scores: np.ndarray) -> None:
        """``wsum``/``emb`` on demand: the detections whose association could depend on their embedding, i.e. with
        a pair that passes the geometry threshold or could pass the fused gates (``emb``: every detection, since an
        appearance-only pair has no geometric gate), then the other detections that may start a track."""
        cfg = self.config
        n_det = aff.shape[0]
        if cfg.association in ("emb", "two_step"):  # two_step here: appearance_when_ambiguous, whose appearance
            need = np.ones(n_det, dtype=bool)  # round may compare any leftover detection
        else:
            thr = cfg.geometry_threshold
            gate = thr if cfg.wsum_geometry_gate is None else cfg.wsum_geometry_gate
            limit = 1.0 - thr if cfg.wsum_cost_threshold is None else cfg.wsum_cost_threshold
            w = cfg.wsum_weight
            # the fused cost w (1 − a) + (1 − w)(1 − S) is at least w (1 − a): no similarity can bring it under limit
            could = (aff >= gate) & (w * (1.0 - aff) <= limit + 1e-12)
            need = ((aff >= thr) | could).any(axis=1)
        fe.request(np.flatnonzero(need), PRIORITY_ASSOCIATION)
        self._request_births(fe, np.flatnonzero(~need), scores)
        self._consumer_requests(fe, None)

    def _count_embeddings(self, fe: FrameEmbeddings | None) -> None:
        if fe is None:
            return
        st = self.embed_stats
        st["frames"] += 1
        st["detections"] += fe.n
        st["crops"] += fe.crops
        st["embedded"] += int(fe.embedded.sum())
        st["over_budget"] += fe.over_budget
        st["batches"] += fe.batches
        for p, k in fe.by_priority.items():
            name = PRIORITY_NAMES.get(p, str(p))
            st["by_priority"][name] = st["by_priority"].get(name, 0) + k

    @property
    def last_frame_crops(self) -> int:
        """Detections embedded (handed to the embedding source) in the last update."""
        return 0 if self.frame_embeddings is None else self.frame_embeddings.crops

    # ------------------------------------------------------------------ helpers
    def _birth(self, det_table: np.ndarray, dets: Detections3D, idx: np.ndarray, emb_rows=None) -> None:
        n, b = self._n, len(idx)
        if n + b > len(self._table):  # grow the capacity geometrically
            cap = max(2 * len(self._table), n + b)
            table = np.zeros((cap, _NUM_COLUMNS))
            table[:n] = self._table[:n]
            labels = np.zeros(cap, dtype=object)
            labels[:n] = self._labels[:n]
            self._table, self._labels = table, labels
        new = det_table[idx]
        block = self._table[n:n + b]
        block[:] = self._new_row
        block[:, _BOX] = new[:, _BOX]
        block[:, 14:21] = new[:, _DET_TO_TRACK]
        block[:, _ID] = np.arange(self._next_id, self._next_id + b)
        self._labels[n:n + b] = dets.labels[idx]
        self._next_id += b
        self._n = n + b
        if not self._unwrapped_yaw and (np.abs(new[:, 3]) > np.pi).any():
            self._unwrapped_yaw = True
        if self.config.uses_appearance:
            got = None if emb_rows is None else emb_rows[idx]
            self.memory.add(got, b)
            if got is not None:
                block[np.all(np.isfinite(got), axis=1), _EMB_FRAME] = self.frame_count

    def _keep(self, mask: np.ndarray) -> None:
        n = self._n
        k = int(np.count_nonzero(mask))
        self._table[:k] = self._table[:n][mask]
        self._labels[:k] = self._labels[:n][mask]
        self._n = k
        if self.config.uses_appearance:
            self.memory.keep(mask)

    def _confirm(self) -> None:
        """Mark the tracks that meet the ``min_hits`` rule this frame; a confirmed track stays confirmed.

        ``count_consecutive_hits``: ``min_hits`` consecutive matches (the streak of a track matched
        this frame) confirm a track, the paper's "min_hits consecutive matches to initialise a
        track". Otherwise AB3DMOT's rule: ``hits`` (all matches, never decreasing) ≥ ``min_hits``.
        """
        t = self._table[: self._n]
        if self.config.count_consecutive_hits:
            met = (t[:, _TSU] == 0) & (t[:, _STREAK] >= self.config.min_hits)
        else:
            met = t[:, _HITS] >= self.config.min_hits
        t[met, _CONFIRMED] = 1.0

    @property
    def confirmed(self) -> np.ndarray:
        """Tracks that have met the ``min_hits`` rule (as of the last update)."""
        return self._table[: self._n, _CONFIRMED] > 0

    def _reportable(self) -> np.ndarray:
        cfg = self.config
        t = self._table[: self._n]
        ok = t[:, _TSU] < cfg.max_age
        if not (cfg.output_initial_frames and self.frame_count <= cfg.min_hits):
            ok &= t[:, _CONFIRMED] > 0
        if not cfg.output_coasting:
            ok &= t[:, _TSU] == 0
        if cfg.output_min_score is not None:
            ok &= t[:, _SCORE_SUM] / np.maximum(t[:, _HITS], 1) >= cfg.output_min_score
        return ok

    def _output(self) -> list[TrackOutput]:
        cfg = self.config
        if self._n == 0:
            return []
        sel = self._reportable().nonzero()[0]
        if len(sel) == 0:
            return []
        t = self._table[sel]
        boxes, vel = t[:, _BOX], t[:, _VEL]
        if self._world_from_cam is not None:
            cam_from_world = np.linalg.inv(self._world_from_cam)
            boxes = transform_boxes(boxes, cam_from_world)
            vel = vel @ cam_from_world[:3, :3].T
        box2d = t[:, _BOX2D]
        if cfg.box2d_source != "detection":
            proj, valid = project_boxes_to_image(boxes, self.P2, self.image_size)
            if cfg.box2d_source == "projection":
                box2d = proj
            else:
                use = (t[:, _TSU] > 0) | ~np.all(np.isfinite(box2d), axis=1)
                box2d = np.where(use[:, None], proj, box2d)
        if cfg.score_source == "mean":
            scores = (t[:, _SCORE_SUM] / np.maximum(t[:, _HITS], 1)).tolist()
        else:
            scores = t[:, _SCORE].tolist()
        confirmed = (t[:, _CONFIRMED] > 0).tolist()
        labels = self._labels[sel].tolist()
        out = []
        new = object.__new__
        for j, (alpha, _, hits, _, age, tsu, tid) in enumerate(t[:, _ALPHA:_ID + 1].tolist()):
            # the frozen dataclass is filled through its __dict__ (its generated __init__ costs
            # several µs per object through object.__setattr__); same fields, same values
            track = new(TrackOutput)
            track.__dict__.update(
                track_id=int(tid), box=boxes[j], score=scores[j], box2d=box2d[j], label=str(labels[j]),
                alpha=alpha, state=COASTING if tsu > 0 else CONFIRMED if confirmed[j] else TENTATIVE,
                hits=int(hits), age=int(age), time_since_update=int(tsu), velocity=vel[j],
            )
            out.append(track)
        return out
