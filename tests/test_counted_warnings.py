"""A sequence's warnings: one line per finding with its count, never one line per frame (issue 30)."""

from __future__ import annotations

from stereocalib.inference.calibrator import counted_warnings


def test_a_warning_that_repeats_over_frames_is_one_line_with_a_count():
    unstable = "the network's fx changes by {} between the pair and its mirror image ({}x its validation sigma)"
    frames = [[unstable.format(316, 2.5)], [], [unstable.format(380, 3.1), "too little texture"], []]
    lines = counted_warnings(frames)
    assert len(lines) == 2
    assert lines[0] == (
        "on 2 of 4 frames: the network's fx changes by 316-380 between the pair and its mirror image "
        "(2.5-3.1x its validation sigma)"
    )
    assert lines[1] == "on 1 of 4 frames: too little texture"


def test_one_frame_keeps_its_own_words():
    assert counted_warnings([["a", "b", "a"]]) == ("a", "b")
