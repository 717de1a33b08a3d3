# Realtime preset for 640x480 cameras (TUM's size): `--config realtime_vga`.
# The `realtime` settings with a smaller feature budget and less oversampling, which a VGA image
# fills as densely as 1200 features fill a KITTI frame. Too few for KITTI's 1226x370 street
# scenes: there it initializes late and drifts (measured in benchmarks/RESULTS.md).
features:
  n_features: 1000        # default 2000
  oversample: 2           # default 3: ORB detects 2x the budget before the grid selection
backend:
  iterations: 3
  window_size: 6
tracking:
  refine_rounds: 3
  refine_iterations: 4
