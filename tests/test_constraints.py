"""Unit tests per constraint with hand-computed cases, and vectorised == per-frame reference."""

from __future__ import annotations

import numpy as np
import pytest

from pbd_bt.recognise.constraints import (C1Active, C2Passive, C3ActiveAffords, C4PassiveAffords, C5Near, C6Far,
                                C7NearLong, C8FarLong, C9MovesWithHand, C10Rotated, C11OnTable, C12Above,
                                FrameData, close_gaps, fill_short_nan_gaps, min_run, runs)
from pbd_bt.observe.demonstration import Demonstration, HandTrack, ObjectTrack
from pbd_bt.recognise.params import Params
from pbd_bt.recognise.reference import all_frame_constraints, all_frame_constraints_loop, c5_loop
from pbd_bt.recognise.scene_analysis import ObjectInfo, SceneAnalysis
from pbd_bt.synth.streams import Script, make_demo


def scene_for(demo, infos, table=None, scale=100.0):
    rest = {k: np.nanmedian(o.box[:3], axis=0) for k, o in demo.objects.items()}
    return SceneAnalysis(infos, table, None, rest, None, scale, demo.up_vector)


def tiny(hand_xy, cup_boxes, bowl_box=(300, 300, 400, 350), fps=10.0):
    """2D demo: one right hand (points), a cup (given boxes per frame) and a static bowl."""
    n = len(hand_xy)
    demo = Demonstration("t", fps, np.arange(n), 2, "px", (0.0, -1.0),
                         {"right": HandTrack("right", np.asarray(hand_xy, float))},
                         {"cup_1": ObjectTrack("cup_1", "cup", np.asarray(cup_boxes, float)),
                          "bowl_1": ObjectTrack("bowl_1", "bowl", np.tile(np.asarray(bowl_box, float), (n, 1)))})
    infos = {"cup_1": ObjectInfo("cup_1", "cup", "Cup", True, frozenset({"pick", "place", "pour"})),
             "bowl_1": ObjectInfo("bowl_1", "bowl", "Bowl", False, frozenset({"accept_pouring"}))}
    return demo, infos


def fd_of(demo, infos, params=Params(), table=None, scale=100.0):
    return FrameData.build(demo, scene_for(demo, infos, table, scale), params)


def test_run_helpers():
    m = np.array([0, 1, 1, 0, 0, 1, 0, 1, 1, 1], bool)
    s, e = runs(m)
    assert s.tolist() == [1, 5, 7] and e.tolist() == [2, 5, 9]
    # gaps of 1 between runs are closed, the gap of 2 (frames 3-4) is not
    assert close_gaps(m, 1).astype(int).tolist() == [0, 1, 1, 0, 0, 1, 1, 1, 1, 1]
    assert close_gaps(m, 2).astype(int).tolist() == [0, 1, 1, 1, 1, 1, 1, 1, 1, 1]
    assert min_run(m, 2).astype(int).tolist() == [0, 1, 1, 0, 0, 0, 0, 1, 1, 1]


def test_fill_short_nan_gaps_interpolates_only_short_inner_gaps():
    a = np.array([[0.0], [np.nan], [2.0], [np.nan], [np.nan], [np.nan], [6.0], [np.nan]])
    out = fill_short_nan_gaps(a, 2)
    assert out[1, 0] == pytest.approx(1.0)          # 1-frame gap filled linearly
    assert np.isnan(out[3:6, 0]).all()               # 3-frame gap > 2 stays unknown
    assert np.isnan(out[7, 0])                       # the end is never extrapolated


def test_object_level_constraints():
    demo, infos = tiny([[0, 0]] * 3, [[0, 0, 10, 10]] * 3)
    fd = fd_of(demo, infos)
    assert C1Active().evaluate(fd, o="cup_1").all() and not C1Active().evaluate(fd, o="bowl_1").any()
    assert C2Passive().evaluate(fd, p="bowl_1").all() and not C2Passive().evaluate(fd, p="cup_1").any()
    assert C3ActiveAffords("pour").evaluate(fd, o="cup_1").all()
    assert not C3ActiveAffords("stir").evaluate(fd, o="cup_1").any()
    assert C4PassiveAffords("accept_pouring").evaluate(fd, p="bowl_1").all()


def test_c5_c6_box_and_centroid_distance():
    # cup box 100..140 x 100..200 (centroid 120, 150); hand 5 px right of the box, level with centroid
    hand = [[145, 150], [200, 150], [120, 150], [np.nan, np.nan]]
    box = [[100, 100, 140, 200]] * 4
    demo, infos = tiny(hand, box)
    fd = fd_of(demo, infos, scale=100.0)          # th_d = 0.35 * 100 = 35 px
    assert fd.th_d == pytest.approx(35.0)
    assert fd.th_d_for("right") == pytest.approx(55.0)   # + 0.2 s wrist allowance: the hand is a point
    # box distances: 5, 60, 0 (inside), unknown
    np.testing.assert_allclose(fd.box_distance("right", "cup_1")[:3], [5, 60, 0])
    np.testing.assert_allclose(fd.centroid_distance("right", "cup_1")[:3], [25, 80, 0])
    assert C5Near().evaluate(fd, h="right", o="cup_1").tolist() == [True, False, True, False]
    assert C6Far().evaluate(fd, h="right", o="cup_1").tolist() == [False, True, False, False]
    # the paper's centroid distance with the same th_d: 25 < 35 near, 80 far
    fdc = fd_of(demo, infos, Params(distance="centroid"))
    assert C5Near().evaluate(fdc, h="right", o="cup_1").tolist() == [True, False, True, False]


def test_c7_c8_need_th_n_consecutive_frames():
    # fps 10, th_n_s 0.2 -> th_n = 2 frames; max_gap 0 to isolate the counting
    hand = [[145, 150], [145, 150], [300, 150], [145, 150], [300, 150], [300, 150]]
    demo, infos = tiny(hand, [[100, 100, 140, 200]] * 6)
    fd = fd_of(demo, infos, Params(max_gap_s=0.0))
    assert fd.th_n == 2
    assert C7NearLong().evaluate(fd, h="right", o="cup_1").tolist() == [True, True, False, False, False, False]
    assert C8FarLong().evaluate(fd, h="right", o="cup_1").tolist() == [False, False, False, False, True, True]


def test_c9_object_moves_with_hand():
    n = 12
    hand = np.array([[150.0 + 10 * i, 150.0] for i in range(n)])
    moving = np.array([[100 + 10 * i, 100, 140 + 10 * i, 200] for i in range(n)], float)
    still = np.tile([100, 100, 140, 200], (n, 1)).astype(float)
    demo, infos = tiny(hand, moving)
    fd = fd_of(demo, infos)
    assert C9MovesWithHand().evaluate(fd, h="right", o="cup_1").all()
    demo2, _ = tiny(hand, still)
    fd2 = fd_of(demo2, infos)
    assert not C9MovesWithHand().evaluate(fd2, h="right", o="cup_1").any()   # hand moves, cup does not
    demo3, _ = tiny(np.tile([150.0, 150.0], (n, 1)), still)
    assert not C9MovesWithHand().evaluate(fd_of(demo3, infos), h="right", o="cup_1").any()  # nothing moves


def test_c10_rotation_from_the_box_diagonal():
    upright = [100, 100, 140, 200]   # 40 x 100: diagonal elevation atan(100/40) = 68.2 deg
    tilted = [80, 130, 180, 170]     # 100 x 40: 21.8 deg
    demo, infos = tiny([[0, 0]] * 5, [upright, upright, upright, tilted, upright])
    fd = fd_of(demo, infos)
    np.testing.assert_allclose(fd.diagonal_angle("cup_1")[[0, 3]], [68.199, 21.801], atol=1e-3)
    assert C10Rotated().evaluate(fd, o="cup_1").tolist() == [False, False, False, True, False]


def test_c10_hand_turned_over_an_upside_down_object():
    # the box of a shaker turned upside down is upright again (no box tilt), but the hand holding
    # it has rolled ~165 degrees since the grasp; a hand turning ~70 degrees while carrying is not
    upright = [100, 100, 140, 200]
    n = 8
    hand = [[120, 150]] * n
    demo, infos = tiny(hand, [upright] * 3 + [[100, 0, 140, 100]] * 5)
    for roll, want in (([80.0] * 3 + [-85.0] * 5, [False] * 3 + [True] * 5),
                       ([80.0] * 3 + [150.0] * 5, [False] * n),          # 70 degrees: reaching, carrying
                       ([80.0, np.nan, 80.0] + [np.nan] * 5, [False] * n)):  # unknown: no evidence
        d = demo.with_(hands={"right": HandTrack("right", np.asarray(hand, float), roll=np.asarray(roll))})
        fd = fd_of(d, infos)
        assert not C10Rotated().evaluate(fd, o="cup_1").any()          # the box alone sees nothing
        assert C10Rotated().evaluate(fd, o="cup_1", h="right").tolist() == want


def test_scene_2d_table_band_and_scale_without_a_detected_table(ontology):
    from pbd_bt.recognise.scene_analysis import analyse_scene
    n = 20
    cup = np.tile([100.0, 300, 140, 360], (n, 1))
    held = np.tile([400.0, 100, 440, 160], (n, 1))        # first seen in the hand, up in the air
    table = np.tile([0.0, 200, 640, 480], (n, 1))          # a detected table's box is not an object size
    hand = np.tile([420.0, 130], (n, 1))
    demo = Demonstration("t", 10.0, np.arange(n), 2, "px", (0.0, -1.0), {"right": HandTrack("right", hand)},
                         {"cup_1": ObjectTrack("cup_1", "cup", cup),
                          "bottle_1": ObjectTrack("bottle_1", "bottle", held),
                          "dining_table_1": ObjectTrack("dining_table_1", "dining table", table)},
                         image_size=(640, 480))
    sc = analyse_scene(demo, ontology, Params())
    assert sc.scale == pytest.approx(np.hypot(40, 60))
    # sideways the table spans the view; in depth, the band of the things at rest, grown by the
    # margin (the bottle first seen in the hand, at y 100-160, does not pull it up)
    s = sc.scale
    np.testing.assert_allclose(sc.table, [0, 200 - s, 640, 480 + s])


def test_c11_on_table_2d():
    table = np.array([0, 50, 500, 400.0])
    demo, infos = tiny([[0, 0]] * 3, [[100, 100, 140, 200], [600, 100, 640, 200], [100, 0, 140, 40]])
    fd = fd_of(demo, infos, table=table)
    assert C11OnTable().evaluate(fd, o="cup_1").tolist() == [True, False, False]


def test_c11_2d_uses_where_the_object_stands_not_its_centroid():
    # T from a detected table box spanning y 250..460 (scale s = 100 px): a tall bottle at the
    # far edge stands on it (bottom y 270) with its centroid above T (y 200); a can at the near
    # edge, its box 15 px past T (= the 0.15 s tolerance there); a lifted cup (bottom y 200); a
    # box 40 px past the near edge (not on this table)
    table = np.array([0, 250, 600, 460.0])
    boxes = [[100, 130, 140, 270], [100, 420, 140, 475], [100, 100, 140, 200], [100, 420, 140, 500]]
    demo, infos = tiny([[0, 0]] * 4, boxes)
    bottom = C11OnTable().evaluate(fd_of(demo, infos, table=table), o="cup_1").tolist()
    assert bottom == [True, True, False, False]
    centroid = C11OnTable().evaluate(fd_of(demo, infos, Params(on_table="centroid"), table=table), o="cup_1")
    assert centroid.tolist() == [False, True, False, True]  # the paper's rule: the centroid in T


def test_c12_above():
    # bowl box 300..400 x 300..350; cup above it, beside it (gap 60 px > sigma 35), and below it
    above = [320, 150, 360, 250]
    beside = [460, 150, 500, 250]
    below = [320, 400, 360, 500]
    demo, infos = tiny([[0, 0]] * 3, [above, beside, below])
    fd = fd_of(demo, infos)
    assert C12Above().evaluate(fd, o="cup_1", p="bowl_1").tolist() == [True, False, False]
    fdc = fd_of(demo, infos, Params(distance="centroid"))
    assert C12Above().evaluate(fdc, o="cup_1", p="bowl_1").tolist() == [True, False, False]


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("distance", ["box", "centroid"])
def test_vectorised_equals_reference_loop(dim, distance, ontology):
    from pbd_bt.recognise.scene_analysis import analyse_scene
    demo, _ = make_demo(Script(dim=dim, noise=0.02, drop_rate=0.05, seed=3))
    params = Params(distance=distance)
    fd = FrameData.build(demo, analyse_scene(demo, ontology, params), params)
    vec = all_frame_constraints(fd)
    loop = all_frame_constraints_loop(fd)
    assert vec.keys() == loop.keys() and len(vec) > 6
    for k in vec:
        assert np.array_equal(vec[k], loop[k]), k
    assert c5_loop(fd, "right", "cup_1").any()
