"""The bookkeeping of a run's state: a second pass over the first frames replaces them."""

import numpy as np

from eetrack.inference.run_state import RunState


def _run(poses, seconds, health, recovered):
    return RunState(np.zeros((2, 1)), np.zeros(2), [np.array([p]) for p in poses],
                    [np.full((15, 3), p) for p in poses], np.zeros((15, 3)), list(seconds),
                    list(seconds), [0.0] * len(seconds), list(health), list(recovered))


def test_a_second_pass_replaces_the_first_frames_and_adds_its_costs():
    # frames 10..15, started at index 2 (frame 12): entries are frames 10, 11, 13, 14, 15
    frames = range(10, 16)
    first = _run([0, 1, 2, 3, 4, 5], [1, 1, 1, 1, 1], [5, 5, 5, 5, 5], [11, 14])
    # back from index 3 (its pose) over indices 2, 1, 0
    again = _run([3, 22, 21, 20], [10, 20, 30], [7, 8, 9], [10])
    out = first.settled(again, start=2, frames=frames)
    assert [float(p[0]) for p in out.poses] == [20, 21, 22, 3, 4, 5]
    assert [float(j[0, 0]) for j in out.joints] == [20, 21, 22, 3, 4, 5]
    # index 2 (the start) has no entry: its 10 s go to the entry after it (index 3's)
    assert out.seconds == [31, 21, 11, 1, 1]
    assert sum(out.seconds) == sum(first.seconds) + sum(again.seconds)
    assert out.health == [9, 8, 5, 5, 5]  # the start's second-pass health has no entry
    assert out.recovered == [10, 14]  # frame 11 was tracked again without a restart
