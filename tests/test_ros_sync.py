"""Approximate time synchronisation shared by the bag replay and the ROS node (pure Python)."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from reidmot.ros.sync import FrameSync

MS = 1_000_000


def test_nearest_image_within_slop_released_once_a_later_image_arrived():
    s = FrameSync(slop_ns=50 * MS)
    s.add_image(0, "img0")
    s.add(98 * MS, "cloud1")
    assert s.pop() == []  # an image nearer to 98 ms may still come
    s.add_image(101 * MS, "img1")
    (fr,) = s.pop()
    assert (fr.payload, fr.image, fr.image_stamp) == ("cloud1", "img1", 101 * MS)


def test_late_image_is_not_used_and_timeout_releases_without_image():
    s = FrameSync(slop_ns=50 * MS)
    s.add(0, "c0", arrival=10.0)
    s.add_image(80 * MS, "late")  # after the cloud but outside the slop
    (fr,) = s.pop()
    assert fr.image is None and fr.image_stamp is None
    s.add(200 * MS, "c1", arrival=11.0)
    assert s.pop(now=11.1, timeout=0.2) == []
    (fr,) = s.pop(now=11.25, timeout=0.2)
    assert fr.payload == "c1" and fr.image is None


def test_pose_nearest_within_slop():
    s = FrameSync(slop_ns=50 * MS)
    s.add_pose(0, "p0")
    s.add_pose(100 * MS, "p1")
    s.add(90 * MS, "c")
    (fr,) = s.pop(flush=True)
    assert fr.pose == "p1"


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 2000), min_size=1, max_size=15, unique=True),
       st.lists(st.integers(0, 2000), min_size=0, max_size=15, unique=True), st.integers(0, 100))
def test_pairing_is_the_nearest_image_within_slop(clouds, images, slop):
    """Whatever the arrival interleaving (images in stamp order), each released cloud gets the nearest image
    within the slop, as computed by brute force over all images — once an image at or after it has arrived."""
    s = FrameSync(slop_ns=slop, keep=100)
    clouds, images = sorted(clouds), sorted(images)
    events = sorted([(c, 1, c) for c in clouds] + [(i, 0, i) for i in images])
    out = []
    for _, kind, t in events:
        (s.add_image if kind == 0 else s.add)(t, t)
        out.extend(s.pop())
    out.extend(s.pop(flush=True))
    assert [f.payload for f in out] == clouds
    for f in out:
        near = [i for i in images if abs(i - f.stamp) <= slop]
        if not near:
            assert f.image is None
        else:
            assert abs(f.image - f.stamp) == min(abs(i - f.stamp) for i in near)
