# Hand-held preset: `--config handheld`. A 30 Hz hand-held camera that mostly turns (TUM fr1_rpy)
# starts its map within a fraction of a second with ORB-SLAM's initialization rules, and makes
# new points only from keyframes far enough apart for their scene depth (ORB-SLAM's check),
# without which a turning camera's map shrinks.
# Measured: benchmarks/RESULTS.md, "TUM fr1_rpy (real hand-held)".
init:
  min_rotation_free_parallax_deg: 0.0  # default 1.0: a turning camera never shows a degree of it
  min_parallax_deg: 1.0                # default 1.5: ORB-SLAM's minParallax
  min_good_share: 0.9                  # default 0: ORB-SLAM's nMinGood, 90% of the inliers triangulated
  min_frames_apart: 5                  # default 1: 1.5 cm of a hand-held step at 30 Hz
  max_frames_apart: 30                 # default 15: the first view is kept while it matches
tracking:
  rotation_prediction: true            # default false: search again from the frame-to-frame rotation
mapping:
  min_baseline_depth_ratio: 0.01       # default 0: ORB-SLAM's check; without it the map shrinks
  min_triangulation_angle_deg: 0.5     # default 1.0: a turning camera's partners are near
