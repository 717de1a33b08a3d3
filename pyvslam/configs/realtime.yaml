# Realtime preset: `--config realtime`. Trades a little accuracy for time per frame.
# Measured trade-off and commands: benchmarks/RESULTS.md, "Visual odometry core" / "Speed".
features:
  n_features: 1200        # default 2000: detection and description scale with the budget
backend:
  iterations: 3           # default 5 LM iterations per local BA
  window_size: 6          # default 8 keyframes in the local BA window
tracking:
  refine_rounds: 3        # default 4 inlier/outlier rounds of the motion-only BA
  refine_iterations: 4    # default 10 Gauss-Newton steps per round
