"""Every notebook runs top to bottom in FAST mode (a failing cell fails the test with the cell's error)."""

from pitrepro.notebooks import run_notebook


def test_01_pose_invariant_representation():
    run_notebook("01_pose_invariant_representation")
