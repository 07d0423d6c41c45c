"""The paper's track filters on hand-built tracks, and segment choice near boundaries."""

import numpy as np
import pytest

from vista_exp.tracking.filters import active_track_mask
from vista_exp.tracking.segments import grid_points, segment_for_frame, segments


def track(steps):
    """A track [T, 2] from per-step (dx, dy) moves, starting at (50, 50)."""
    return np.concatenate([[[50.0, 50.0]], 50.0 + np.cumsum(np.asarray(steps, float), 0)])


T = 33  # 32 steps
STATIC = track([[0, 0]] * (T - 1))
JITTER = track([[0.6, -0.6], [-0.6, 0.6]] * ((T - 1) // 2))  # L1 1.2 px a step: mean below 2
STEADY = track([[2.0, 1.0]] * (T - 1))  # L1 3 px every step
JUMPING = track([[2.0, 1.0]] * 15 + [[11.0, 0.0]] + [[2.0, 1.0]] * 16)  # one 11 px step
BRIEF = track([[30 / 7, 0.0]] * 7 + [[0.0, 0.0]] * 25)  # moves in 7/32 < 1/4 of the steps; mean 30/32 px
BRIEF_FAST = track([[9.0, 0.0]] * 7 + [[0.0, 0.0]] * 25)  # mean 63/32 < 2 px too
BURSTS = track(([[9.0, 0.0]] + [[0.0, 0.0]] * 3) * 8)  # mean 2.25 px but moving in 8/32 = 1/4 of the steps
RARE = track(([[9.5, 0.0]] + [[0.0, 0.0]] * 4) * 6 + [[0.0, 0.0]] * 2)  # mean 1.78 < 2


def test_the_three_filters_on_hand_built_tracks():
    tracks = np.stack([STATIC, JITTER, STEADY, JUMPING, BRIEF, BRIEF_FAST, BURSTS, RARE])
    assert active_track_mask(tracks).tolist() == [False, False, True, False, False, False, True, False]


def test_moving_fraction_threshold_is_inclusive_at_one_quarter():
    fewer = track(([[9.0, 0.0]] + [[0.0, 0.0]] * 3) * 7 + [[0.0, 0.0]] * 4)  # 7/32 steps move, mean 1.97
    assert not active_track_mask(fewer[None])[0]
    assert active_track_mask(BURSTS[None], min_moving_frac=0.25)[0]
    assert not active_track_mask(BURSTS[None], min_moving_frac=0.26)[0]


def test_thresholds_are_parameters():
    assert active_track_mask(JUMPING[None], max_jump=12.0)[0]
    assert not active_track_mask(STEADY[None], min_mean_disp=3.5)[0]
    assert active_track_mask(JITTER[None], min_mean_disp=1.0, min_moving_frac=0.25)[0]


def test_invisible_steps_are_left_out():
    vis = np.ones((1, T), bool)
    vis[0, 16] = False  # hides the two steps around the jump's start frame
    assert not active_track_mask(JUMPING[None])[0]
    assert active_track_mask(JUMPING[None], visible=vis)[0]
    assert not active_track_mask(STEADY[None], visible=np.zeros((1, T), bool))[0]


def test_segments_libero_and_calvin():
    assert segments(70) == [(0, 32), (16, 48), (32, 64), (48, 70), (64, 70)]
    assert segments(20) == [(0, 20), (16, 20)]
    assert segments(50, length=None) == [(0, 50)]


@pytest.mark.parametrize(
    "t,expected",
    [(0, (0, 32)), (15, (0, 32)), (16, (16, 48)), (31, (16, 48)), (32, (32, 50)), (47, (32, 50)), (48, (48, 50)), (49, (48, 50))],
)
def test_segment_choice_near_boundaries_and_the_episode_end(t, expected):
    assert segment_for_frame(t, 50) == expected
    start, end = expected
    assert start <= t < start + 16


def test_grid_is_900_points_inside_the_image():
    g = grid_points(128, 128)
    assert g.shape == (900, 2) and g.min() > 0 and g.max() < 128
    assert len(np.unique(g[:, 0])) == 30


def moving_texture(T=12, size=96, step=(1.5, -1.0), seed=0):
    """A smooth random texture translated by `step` px per frame (subpixel shifts by warpAffine)."""
    import cv2

    rng = np.random.default_rng(seed)
    base = cv2.GaussianBlur(rng.integers(0, 255, (size * 2, size * 2), dtype=np.uint8), (0, 0), 2.0)
    frames = []
    for t in range(T):
        m = np.float32([[1, 0, step[0] * t - size / 2], [0, 1, step[1] * t - size / 2]])
        g = cv2.warpAffine(base, m, (size, size), flags=cv2.INTER_LINEAR)
        frames.append(np.repeat(g[:, :, None], 3, -1))
    return np.stack(frames)


def test_lk_recovers_a_known_translation_and_marks_lost_points():
    from vista_exp.tracking.lk import LKTracker

    frames = moving_texture()
    grid = grid_points(96, 96, 8)
    grid = grid[(grid[:, 0] > 20) & (grid[:, 0] < 76) & (grid[:, 1] > 20) & (grid[:, 1] < 76)]
    queries = np.concatenate([np.full((len(grid), 1), 4.0), grid], 1)  # query at frame 4: forward and backward
    tracks, visible = LKTracker()(frames, queries)
    truth = grid[:, None, :] + (np.arange(12) - 4)[None, :, None] * np.array([1.5, -1.0])
    err = np.linalg.norm(tracks - truth, axis=-1)[visible]
    assert visible.mean() > 0.9 and np.median(err) < 0.5
    # a point pushed off the image loses visibility
    edge = np.array([[0.0, 95.0, 48.0]])
    _, vis = LKTracker()(frames, edge)
    assert vis[0, 0] and not vis[0, -1]


def test_lk_tracks_feed_the_filters():
    from vista_exp.tracking.lk import LKTracker

    frames = moving_texture(T=33, step=(2.0, 1.0))
    grid = grid_points(96, 96, 6)
    tracks, visible = LKTracker()(frames, np.concatenate([np.zeros((len(grid), 1)), grid], 1))
    mask = active_track_mask(tracks, visible)
    assert mask.any()  # 3 px a step in L1, under the jump threshold


def test_overlay_draws_each_track_in_its_own_colour_and_leaves_the_input():
    from vista_exp.data.overlay import draw_tracks, track_colours

    img = np.zeros((64, 64, 3), np.uint8)
    tracks = np.array([[[10, 10], [20, 10], [30, 10]], [[10, 50], [10, 40], [12, 30]]], np.float32)
    out = draw_tracks(img, tracks)
    assert img.sum() == 0 and out.shape == img.shape and out.dtype == np.uint8
    colours = track_colours(2)
    assert len({tuple(c) for c in colours}) == 2
    assert (np.abs(out[10, 15].astype(int) - colours[0]).max() < 40) and (np.abs(out[45, 10].astype(int) - colours[1]).max() < 40)
    np.testing.assert_array_equal(draw_tracks(img + 7, np.zeros((0, 8, 2), np.float32)), img + 7)  # no tracks: plain
    hidden = draw_tracks(img, tracks, visible=np.array([[True, True, True], [True, False, False]]))
    assert hidden[45, 10].sum() == 0  # a track with one visible point is not drawn


def test_track_prompt_is_the_papers():
    from vista_exp.data.prompts import TRACK, PromptTemplate

    assert PromptTemplate(TRACK).render("Pick up the black bowl", 8) == (
        "In: The visual trajectory depicts a way to pick up the black bowl. What 8 step actions should the robot take to follow it?\nOut: "
    )


def test_frame_tracks_sample_active_ones_from_t_seeded():
    from vista_exp.tracking.sampling import frame_tracks

    rng = np.random.default_rng(0)
    seg = rng.normal(size=(40, 32, 2)).astype(np.float32)
    vis = np.ones((40, 32), bool)
    active = np.zeros(40, bool)
    active[::2] = True  # 20 active
    pts, v = frame_tracks(seg, vis, active, seg_start=16, t=20, length=8, n=16, rng=np.random.default_rng(1))
    assert pts.shape == (16, 8, 2) and v.shape == (16, 8)
    again, _ = frame_tracks(seg, vis, active, 16, 20, 8, 16, np.random.default_rng(1))
    np.testing.assert_array_equal(pts, again)
    rows = [int(np.flatnonzero((seg[:, 4] == p[0]).all(-1))[0]) for p in pts]
    assert all(r % 2 == 0 for r in rows)  # only active tracks
    # near the segment end the window is cut; with fewer active tracks than n, all are used
    few = np.zeros(40, bool)
    few[:3] = True
    pts, _ = frame_tracks(seg, vis, few, 16, 45, 8, 16, np.random.default_rng(1))
    assert pts.shape == (3, 3, 2)
    none, _ = frame_tracks(seg, vis, np.zeros(40, bool), 16, 20, 8, 16, np.random.default_rng(1))
    assert none.shape[0] == 0  # flagged: no active track


def test_drawing_changes_pixels_only_near_the_tracks():
    from vista_exp.data.overlay import draw_tracks

    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (96, 96, 3), dtype=np.uint8)
    tracks = np.array([[[20, 20], [30, 24], [40, 30]], [[70, 80], [60, 70], [50, 64]]], np.float32)
    width = 2
    out = draw_tracks(img, tracks, width=width)
    changed = np.argwhere((out != img).any(-1))[:, ::-1].astype(float)  # (x, y)
    assert len(changed) > 20

    def distance_to_polyline(p, line):
        d = []
        for a, b in zip(line[:-1], line[1:]):
            ab = b - a
            s = np.clip(((p - a) @ ab) / (ab @ ab), 0, 1)
            d.append(np.linalg.norm(p - (a + s[:, None] * ab), axis=1))
        return np.min(d, 0)

    near = np.min([distance_to_polyline(changed, line) for line in tracks], 0)
    # antialiased line of width w plus the arrowhead (tip 0.3 of the last segment, ~4 px here)
    assert near.max() <= width + 4.5


@pytest.mark.parametrize("size,active", [(256, False), (128, True)])
def test_filter_thresholds_scale_with_the_frame_size(size, active):
    """A point moving 1.5 px a step is static at 256 px (the paper's 2 px), but the same motion seen in a
    128-px frame passes the 1 px that 2 px at 256 scales to; a 7 px step is a jump at 128 px (10 px -> 5 px)."""
    from conftest import compose_cfg

    from vista_exp.tracking.annotate import TrackSettings, annotate_frames

    T = 8

    def tracker(frames, queries, oracle=None):  # fixed tracks for the grid's first two points, the rest static
        n = len(frames)
        tracks = np.repeat(queries[:, None, 1:], n, 1).astype(np.float64)
        tracks[0] = np.stack([10 + 1.5 * np.arange(n), np.full(n, 10.0)], -1)  # steady, 1.5 px a step
        tracks[1] = tracks[0]
        tracks[1, n // 2 :, 0] += 7.0  # the same, with one 8.5 px step
        return tracks, np.ones(tracks.shape[:2], bool)

    cfg = compose_cfg("output_dir=/tmp/x", "tracks.segment_length=8", "tracks.segment_stride=4")
    s = TrackSettings.from_cfg(cfg.tracks, 8)
    assert s.pixel_thresholds(128) == (1.0, 5.0) and s.pixel_thresholds(256) == (2.0, 10.0)
    out = annotate_frames(np.zeros((T, size, size, 3), np.uint8), tracker, s, np.random.default_rng(0))
    assert out["active"][0] == int(active)  # the steady point only: the jumpy one fails at 128 px, moves too little at 256
