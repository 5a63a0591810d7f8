"""Comparisons with ground truth, used by ``reenact bench`` and the tests; the method in
``stages/`` never reads ground truth.

- :mod:`.ground_truth` reads what a sample clip ships (trajectories, camera poses, GPS error,
  crash facts);
- :mod:`.trajectory` scores a trajectory (ATE, RPE, yaw, speed);
- :mod:`.poses` scores SfM keyframe poses;
- :mod:`.fuse` and :mod:`.simulate` are the benchmark sections of those stages.
"""
